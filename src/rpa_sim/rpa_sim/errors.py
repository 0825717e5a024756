"""rpa_sim's error: a stand-in for the world set up with bad values."""

from __future__ import annotations

from rpa_camera.errors import CameraError


class SimError(CameraError):
    """A simulated camera, trajectory or image effect set up with bad values (a :class:`CameraError`, as it
    was when the renderer lived in rpa_camera: callers that catch camera errors keep catching it)."""
