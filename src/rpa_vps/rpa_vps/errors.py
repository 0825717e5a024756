"""Error types of rpa_vps. Every one is a :class:`rpa_common.errors.UserError`."""

from __future__ import annotations

from rpa_common.errors import UserError


class VpsError(UserError):
    """Base of rpa_vps errors."""


class ImageCodecError(VpsError):
    """A sensor_msgs/Image that cannot be converted (bad size, step or encoding)."""


class CameraInfoError(VpsError):
    """A camera_info YAML or CameraInfo message that is missing fields or holds bad values."""


class CameraSourceError(VpsError):
    """A camera source that cannot be opened (no such device, file, folder or stream)."""


class CalibrationError(VpsError):
    """Calibration input that cannot give a calibration (no board found, mixed sizes, ...)."""
