"""Chessboard corner detection for calibration.

Two detectors, as in OpenCV:

- ``classic``: ``findChessboardCorners`` (adaptive threshold + image normalisation),
  then ``cornerSubPix``. ``CALIB_CB_FAST_CHECK`` first rejects a frame without a board: on
  a plain, slightly noisy 720p frame the classic detector alone took 6.6 s here, with the
  fast check 5 ms (test/bench/bench_calibration.py). But the check also rejects boards
  whose squares are smaller than about 12-14 px, which the detector itself still finds
  down to about 7 px; so it is off by default, and on for video and live input (ROS).
- ``sb``: ``findChessboardCornersSB`` (sector-based; more robust to blur and noise),
  followed by the same ``cornerSubPix``.

The ``cornerSubPix`` window is adaptive by default: its half-size is 0.4 of the
smallest spacing between neighbouring corners, capped at 11 px (OpenCV's sample
value). A fixed 11 px window reaches past the outer corners onto the board's edge in
foreshortened views: on OpenCV's own ``left02.jpg`` it pulls the first column by up to
4.8 px, which is what makes that image the outlier of OpenCV's published calibration.

Corners are returned as an (N, 2) float64 array in the board's row-major order
(``pattern_size`` = (inner columns, inner rows)), normalised so that the first corner
is the upper one of the two possible orderings (as ROS camera_calibration does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rpa_camera.errors import CalibrationError
from rpa_camera.target import ChessboardTarget, grid_is_regular

DETECTORS = ("classic", "sb")
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)  # OpenCV and ROS
MAX_SUBPIX_HALF_WINDOW = 11
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
# SB for finding the board only: its own sub-pixel modes (ACCURACY, EXHAUSTIVE) cost 4-6x the
# time at 720p and, measured on renders, localise worse (median 0.08 px) than the adaptive
# cornerSubPix that follows (0.03 px)
SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE


@dataclass(frozen=True)
class DetectorConfig:
    """How to find the board.

    ``fast_check``: quick rejection of frames without a board (``CALIB_CB_FAST_CHECK``;
    for SB, ``checkChessboard``). ``subpix_window``: half-size of the ``cornerSubPix`` window in pixels, or ``None``
    for the adaptive window. ``border_px``: a detection with any corner closer than this
    to the image edge is refused (sub-pixel refinement is unreliable there; ROS uses 8).
    """

    method: str = "classic"
    fast_check: bool = False
    subpix_window: int | None = None
    border_px: float = 8.0

    def __post_init__(self) -> None:
        if self.method not in DETECTORS:
            raise CalibrationError(f"unknown detector '{self.method}' (choose from: {', '.join(DETECTORS)})")
        if self.subpix_window is not None and self.subpix_window < 1:
            raise CalibrationError(f"subpix window must be >= 1 px, got {self.subpix_window}")
        if self.border_px < 0:
            raise CalibrationError(f"border must be >= 0 px, got {self.border_px}")


@dataclass
class Detection:
    """One board found in one image."""

    corners: np.ndarray  # (N, 2) float64 pixels, row-major board order
    pattern_size: tuple[int, int]  # (inner columns, inner rows)
    image_size: tuple[int, int]  # (width, height)
    subpix_half_window: int | None = None


def to_gray8(image: np.ndarray) -> np.ndarray:
    """An 8-bit single-channel view of a mono / BGR / BGRA image (16-bit is scaled down)."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3:
        code = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}.get(img.shape[2])
        if code is None:
            raise CalibrationError(f"cannot use an image with {img.shape[2]} channels")
        img = cv2.cvtColor(img, code)
    if img.ndim != 2 or img.size == 0:
        raise CalibrationError(f"not an image: array of shape {np.shape(image)}")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise CalibrationError(f"unsupported image type {img.dtype} (need 8- or 16-bit)")
    return np.ascontiguousarray(img)


def min_corner_spacing(corners: np.ndarray, pattern_size: tuple[int, int]) -> float:
    """Smallest distance between neighbouring corners along a row or a column (pixels)."""
    cols, rows = pattern_size
    grid = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    d_row = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    d_col = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    return float(min(d_row.min(), d_col.min()))


def adaptive_half_window(corners: np.ndarray, pattern_size: tuple[int, int]) -> int:
    spacing = min_corner_spacing(corners, pattern_size)
    return int(max(2, min(MAX_SUBPIX_HALF_WINDOW, math.floor(0.4 * spacing))))


def _normalise_order(corners: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray:
    """Of the orderings a detector may return, pick one deterministically.

    For a non-square pattern the detectors may return the 180-degree-rotated order;
    keep the one whose first corner is higher in the image (then further left).
    """
    first, last = corners[0], corners[-1]
    if (first[1], first[0]) > (last[1], last[0]):
        return corners[::-1].copy()
    return corners


def find_corners(image: np.ndarray, target: ChessboardTarget,
                 config: DetectorConfig | None = None) -> Detection | None:
    """Find the board in ``image``; ``None`` when it is not (fully) visible, too close to
    the image edge, or found as a broken grid (:func:`rpa_camera.target.grid_is_regular`)."""
    config = config or DetectorConfig()
    gray = to_gray8(image)
    h, w = gray.shape
    pattern = target.pattern_size
    if config.method == "sb":
        # SB has no fast-check flag; checkChessboard is the test FAST_CHECK runs.
        if config.fast_check and not cv2.checkChessboard(gray, pattern):
            return None
        ok, corners = cv2.findChessboardCornersSB(gray, pattern, flags=SB_FLAGS)
    else:
        flags = CLASSIC_FLAGS | (cv2.CALIB_CB_FAST_CHECK if config.fast_check else 0)
        ok, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not ok or corners is None or len(corners) != pattern[0] * pattern[1]:
        return None
    pts = corners.reshape(-1, 2).astype(np.float64)
    b = config.border_px
    if np.any(pts[:, 0] < b) or np.any(pts[:, 1] < b) or np.any(pts[:, 0] > w - 1 - b) or np.any(pts[:, 1] > h - 1 - b):
        return None
    if not grid_is_regular(pts, target):
        return None
    half = config.subpix_window or adaptive_half_window(pts, pattern)
    refined = cv2.cornerSubPix(gray, pts.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1),
                               SUBPIX_CRITERIA)
    pts = refined.reshape(-1, 2).astype(np.float64)
    return Detection(_normalise_order(pts, pattern), pattern, (w, h), half)


def guess_pattern_size(image: np.ndarray) -> tuple[int, int] | None:
    """The chessboard (inner columns, inner rows) visible in ``image``, or ``None``.

    Only used to explain a wrong ``--pattern``. ``findChessboardCornersSB`` with
    ``CALIB_CB_LARGER`` reports the size of the whole board it grew from a 3x3 seed;
    that size (and one less in either direction, as the seed sometimes over-grows) is
    then confirmed with the classic detector.
    """
    gray = to_gray8(image)
    flags = cv2.CALIB_CB_LARGER | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, _, meta = cv2.findChessboardCornersSBWithMeta(gray, (3, 3), flags)
    if not ok or meta is None:
        return None
    rows, cols = meta.shape[:2]
    candidates = {(max(c, r), min(c, r)) for c in (cols, cols - 1) for r in (rows, rows - 1) if min(c, r) >= 3}
    for cand in sorted(candidates, key=lambda s: -(s[0] * s[1])):
        found, _ = cv2.findChessboardCorners(gray, cand, flags=CLASSIC_FLAGS)
        if found:
            return cand
    return None
