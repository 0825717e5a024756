"""Faults of the camera sources (issue 9), without ROS: worker threads never die silently.

The root cause of the dead camera threads was an event sink that raises: rclpy's logger
raises ``ValueError: Logger severity cannot be changed between calls`` when one call site
logs at a second severity. ``rclpy_like_sink`` (conftest.py) is exactly that call site (the real rclpy
logger, which needs no ``rclpy.init``), so these tests reproduce the fault itself.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rpa_camera.camera_sources import ImageFolderSource, OutputFormat
from rpa_camera.errors import CameraSourceError


# ---- an image folder with corrupt images ---------------------------------------------------------------
def _folder_with_bad_images(tmp_path: Path) -> tuple[Path, list[str]]:
    good = []
    for i in range(5):
        name = f"f{i}.png"
        cv2.imwrite(str(tmp_path / name), np.full((24, 32, 3), 40 * i, np.uint8))
        good.append(name)
    (tmp_path / "f1b.png").write_bytes(b"\x89PNG\r\n\x1a\n but the rest is garbage")  # corrupt
    jpg = cv2.imencode(".jpg", np.full((24, 32, 3), 99, np.uint8))[1].tobytes()
    (tmp_path / "f2b.jpg").write_bytes(jpg[:20])  # truncated to its header
    cv2.imwrite(str(tmp_path / "f3b.tiff"), np.full((24, 32), 0.5, np.float32))  # decodes, not a camera frame
    return tmp_path, good


def test_folder_with_corrupt_images_skips_counts_reports_once_and_goes_on(tmp_path: Path, rclpy_like_sink) -> None:
    folder, good = _folder_with_bad_images(tmp_path)
    sink = rclpy_like_sink()
    with ImageFolderSource(folder, fps=500, loop=True, output=OutputFormat(encoding="mono8"), on_event=sink) as src:
        frames = [src.next_frame(1.0) for _ in range(3 * len(good))]
    assert [f.name for f in frames] == good * 3  # every good image, in order, pass after pass
    assert [int(f.image[0, 0]) for f in frames[:5]] == [0, 40, 80, 120, 160]
    s = src.snapshot()
    assert s.read_failures == 3 * 3  # 3 bad files per pass, each counted every time
    assert s.loops == 2
    warned = sink.at("warning")
    for bad in ("f1b.png", "f2b.jpg", "f3b.tiff"):
        assert sum(bad in m for m in warned) == 1, warned  # reported once, not at every pass
    assert "f3b.tiff" in s.last_error or "f1b.png" in s.last_error or "f2b.jpg" in s.last_error
    assert sink.raised >= 1  # the sink did raise (warning, then info at the end of the pass) ...
    assert len(frames) == 15  # ... and nothing was lost to it


def test_folder_whose_images_are_all_unreadable_is_one_clear_error(tmp_path: Path, rclpy_like_sink) -> None:
    (tmp_path / "a.png").write_bytes(b"nope")
    (tmp_path / "b.jpg").write_bytes(b"")
    src = ImageFolderSource(tmp_path, fps=100, loop=True, on_event=rclpy_like_sink()).open()
    for _ in range(2):  # a retry (the node restarts its capture) fails the same clear way, never hangs
        with pytest.raises(CameraSourceError, match="no frame could be read"):
            src.next_frame(1.0)
    assert src.snapshot().read_failures == 4
    src.close()
