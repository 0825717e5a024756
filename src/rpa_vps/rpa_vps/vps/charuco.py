"""ChArUco pad detection for the VPS: image / object point correspondences from any part of the pad.

A ChArUco board (:class:`rpa_camera.target.CharucoTarget`) is a chessboard whose white squares
hold ArUco markers. Each marker has its own id, so every chessboard corner found next to a
decoded marker is known by identity, not by its place in a complete grid:

- a **partial view** (the pad overflowing the frame on the last metre of a landing, or half of it
  beyond the frame's edge) still gives correspondences, as long as a few markers are whole;
- there is **no half-turn ambiguity**: a marker's id and the order of its corners are the same
  whichever way the pad is turned, unlike a plain chessboard's grid (7 x 5 inner corners look the
  same after 180 degrees).

The corners come from :class:`rpa_camera.charuco.CharucoFinder` (one marker pass for every board
of a nested pad, OpenCV's ChArUco interpolation and sub-pixel refinement per board). The planar
two-fold ambiguity of PnP (a tilt mirrored about the line of sight) is another matter;
:func:`rpa_vps.vps.pose.solve_pose` handles it as for the chessboard.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from rpa_camera.charuco import CharucoFinder, collinear
from rpa_camera.target import CharucoTarget


class CharucoPath(StrEnum):
    """VpsStatus.detector_path of a ChArUco detection."""

    CHARUCO = "charuco"


@dataclass(frozen=True)
class CharucoConfig:
    min_corners: int = 4
    """Fewer corners than this (or all on one line) is no detection: PnP needs four non-collinear points."""
    min_markers: int = 2
    """Markers beside a corner needed to interpolate it (OpenCV's ``minMarkers``; a corner has two). 1 also
    takes a board's rim corners seen beside one marker, whose refinement window reaches past the board:
    measured on the nested pad's small board at 1.2-1.6 m, 2-3 px off (RMS 0.5-0.8 px) against 0.1-0.7 px."""


@dataclass
class CharucoDetection:
    corners: np.ndarray
    """(N, 2) float64 corner pixels in the full-resolution (distorted) image."""
    object_points: np.ndarray
    """(N, 3) the same corners in the target frame."""
    ids: np.ndarray
    """(N,) their rows in :attr:`CharucoTarget.object_points`, increasing."""
    markers: int
    per_board: tuple[int, ...]
    square_px: float
    path: CharucoPath = CharucoPath.CHARUCO


class CharucoDetector:
    """Detector for one image stream of a ChArUco pad; keeps the last frame's timing."""

    def __init__(self, target: CharucoTarget, config: CharucoConfig = CharucoConfig()) -> None:
        self.target = target
        self.config = config
        self.finder = CharucoFinder(target, config.min_markers)
        self.last_timing_ms: dict[str, float] = {}

    def detect(self, gray: np.ndarray, predicted: np.ndarray | None = None) -> CharucoDetection | None:
        """Correspondences in ``gray`` (uint8, H x W), None when fewer than ``min_corners`` usable
        (non-collinear) corners were found. ``predicted`` (the chessboard detector's ROI hint) is not
        used: markers are searched over the whole frame."""
        t0 = time.perf_counter()
        found = self.finder.find(gray)
        self.last_timing_ms = {"charuco": (time.perf_counter() - t0) * 1e3}
        if found is None or len(found.rows) < self.config.min_corners:
            return None
        obj = self.target.object_points[found.rows]
        if collinear(obj):
            return None
        return CharucoDetection(found.corners, obj, found.rows, found.markers, found.per_board, found.square_px)
