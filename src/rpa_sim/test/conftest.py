"""rpa_camera's camera-source test fixtures (``take_frames``, ``rclpy_like_sink``), shared with the tests here of
the simulated camera source: loaded from rpa_camera's test conftest by path, because pytest's importlib mode
keeps test modules from importing each other (and one home beats a copy)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_CAMERA_CONFTEST = Path(__file__).resolve().parents[2] / "rpa_camera" / "test" / "conftest.py"
_spec = importlib.util.spec_from_file_location("rpa_camera_test_conftest", _CAMERA_CONFTEST)
_camera = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_camera)

take_frames = _camera.take_frames
rclpy_like_sink = _camera.rclpy_like_sink
