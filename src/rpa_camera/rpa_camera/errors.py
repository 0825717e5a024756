"""Error types of rpa_camera. Every one is a :class:`rpa_common.errors.UserError`."""

from __future__ import annotations

from rpa_common.errors import UserError


class CameraError(UserError):
    """Base of rpa_camera errors."""


class ImageCodecError(CameraError):
    """A sensor_msgs/Image that cannot be converted (bad size, step or encoding)."""


class CameraInfoError(CameraError):
    """A camera_info YAML or CameraInfo message that is missing fields or holds bad values."""


class CameraSourceError(CameraError):
    """A camera source that cannot be opened (no such device, file, folder or stream)."""


class CalibrationError(CameraError):
    """Calibration input that cannot give a calibration (no board found, mixed sizes, ...)."""


class TargetError(CameraError):
    """A target (board) description that holds bad values."""
