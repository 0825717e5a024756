"""Calibration input: a folder of images or a video file, as (name, image) frames.

Errors are :class:`CalibrationError` with one clear line: a missing or empty folder,
an image that cannot be decoded (unless the caller collects skipped images), images of
mixed sizes, a video that cannot be opened.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from rpa_camera.errors import CalibrationError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".pbm", ".webp")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv", ".h264")


def list_images(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    if not folder.exists():
        raise CalibrationError(f"no such folder: {folder}")
    if not folder.is_dir():
        raise CalibrationError(f"not a folder: {folder}")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CalibrationError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in folder {folder}")
    return files


def read_gray(path: str | Path) -> np.ndarray:
    path = Path(path)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise CalibrationError(f"cannot read image {path}: {exc.strerror or exc}") from None
    try:
        img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    except cv2.error:
        img = None
    if img is None:
        raise CalibrationError(f"cannot decode image {path} (empty, truncated or not an image)")
    return img


def iter_folder(folder: str | Path, skipped: list[tuple[str, str]] | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Every image of ``folder`` in name order, as 8-bit gray; all must share one size.

    Without ``skipped`` an image that cannot be decoded raises :class:`CalibrationError`.
    With a list, such an image is skipped and ``(name, reason)`` appended to it, so one
    corrupt file does not cost the whole run; when no image at all is readable, the
    error names the first failure.
    """
    size = first = None
    files = list_images(folder)
    for path in files:
        try:
            img = read_gray(path)
        except CalibrationError as exc:
            if skipped is None:
                raise
            skipped.append((path.name, str(exc)))
            continue
        shape = (img.shape[1], img.shape[0])
        if size is None:
            size, first = shape, path.name
        elif shape != size:
            raise CalibrationError(f"mixed image sizes: {path.name} is {shape[0]}x{shape[1]}, "
                                   f"{first} is {size[0]}x{size[1]} (calibrate one camera mode at a time)")
        yield path.name, img
    if size is None and skipped:
        raise CalibrationError(f"none of the {len(files)} image(s) in {folder} could be read "
                               f"(first: {skipped[0][1]})")


def open_video(path: str | Path) -> cv2.VideoCapture:
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"no such video file: {path}")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise CalibrationError(f"cannot open video {path} (unknown format or codec)")
    return cap


def video_frame_count(path: str | Path) -> int:
    cap = open_video(path)
    try:
        return max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
    finally:
        cap.release()


def iter_video(path: str | Path, step: int = 1) -> Iterator[tuple[str, np.ndarray]]:
    """Every ``step``-th frame of a video as 8-bit gray, named ``frame_000123``."""
    if step < 1:
        raise CalibrationError(f"frame step must be >= 1, got {step}")
    cap = open_video(path)
    try:
        index = 0
        got_any = False
        while True:
            if index % step == 0:
                ok, frame = cap.read()
            else:
                ok = cap.grab()
                frame = None
            if not ok:
                break
            got_any = True
            if frame is not None:
                gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                yield f"frame_{index:06d}", gray
            index += 1
        if not got_any:
            raise CalibrationError(f"video {path} holds no decodable frame")
    finally:
        cap.release()


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES
