"""ChArUco corners in an image: the one home of the marker pass and the per-board interpolation.

Used by the VPS (:mod:`rpa_vps.vps.charuco`) and by calibration (:mod:`rpa_camera.calibration.charuco`).
One ``cv2.aruco.ArucoDetector`` pass finds the markers of every board of a pad
(:class:`rpa_camera.target.CharucoTarget`; a nested pad has two boards with disjoint ids), then each
board's ``cv2.aruco.CharucoDetector.detectBoard`` interpolates and sub-pixel refines the chessboard
corners next to its own markers. Corner ids become rows of the pad's ``object_points``; corners the
pad does not use (overprinted by an inner board) are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rpa_camera.target import CharucoTarget


@dataclass
class CharucoCorners:
    rows: np.ndarray
    """(N,) rows of the pad's ``object_points``, increasing."""
    corners: np.ndarray
    """(N, 2) float64 pixels of those corners in the image (distorted, as seen)."""
    markers: int
    """Markers decoded, all boards."""
    per_board: tuple[int, ...]
    """Corners used per board (outer first)."""
    square_px: float
    """Median image distance between corners that neighbour on their board (px); NaN if none do."""


class CharucoFinder:
    """Finds a pad's ChArUco corners; build once per pad (it holds OpenCV's detectors)."""

    def __init__(self, target: CharucoTarget, min_markers: int = 2) -> None:
        if not isinstance(target, CharucoTarget):
            raise TypeError(f"a ChArUco finder needs a CharucoTarget, got {type(target).__name__}")
        self.target = target
        self._aruco = cv2.aruco.ArucoDetector(target.aruco_dictionary(), cv2.aruco.DetectorParameters())
        self._boards = []
        for lv in target.levels:
            cp = cv2.aruco.CharucoParameters()
            cp.minMarkers = int(min_markers)
            self._boards.append((lv, cv2.aruco.CharucoDetector(lv.board.cv_board(), cp),
                                 frozenset(int(i) for i in lv.board.marker_ids)))

    def find(self, gray: np.ndarray) -> CharucoCorners | None:
        """The corners in ``gray`` (uint8, H x W), None when no marker or no corner was found."""
        marker_corners, marker_ids, _ = self._aruco.detectMarkers(gray)
        if marker_ids is None or len(marker_ids) == 0:
            return None
        marker_ids = np.asarray(marker_ids).reshape(-1)
        rows, pix, counts, spacing = [], [], [], []
        for lv, det, ids in self._boards:
            sel = [k for k, m in enumerate(marker_ids) if int(m) in ids]
            ci = None
            if sel:
                cc, ci, _, _ = det.detectBoard(gray, markerCorners=tuple(marker_corners[k] for k in sel),
                                               markerIds=marker_ids[sel].reshape(-1, 1))
            if ci is None or len(ci) == 0:
                counts.append(0)
                continue
            ci = np.asarray(ci).reshape(-1)
            cc = np.asarray(cc, dtype=np.float64).reshape(-1, 2)
            ok = lv.index[ci] >= 0
            counts.append(int(ok.sum()))
            rows.append(lv.index[ci[ok]])
            pix.append(cc[ok])
            spacing.extend(_neighbour_spacing(ci[ok], cc[ok], lv.board.inner_cols))
        if not any(counts):
            return None
        r = np.concatenate(rows)
        order = np.argsort(r)
        return CharucoCorners(r[order], np.vstack(pix)[order], len(marker_ids), tuple(counts),
                              float(np.median(spacing)) if spacing else float("nan"))


def _neighbour_spacing(ids: np.ndarray, px: np.ndarray, cols: int) -> list[float]:
    """Image distances between corners that are row or column neighbours on their board."""
    where = {int(i): k for k, i in enumerate(ids)}
    out = []
    for k, i in enumerate(ids):
        right = int(i) + 1 if (int(i) + 1) % cols else None
        for j in (right, int(i) + cols):
            if j is not None and j in where:
                out.append(float(np.linalg.norm(px[where[j]] - px[k])))
    return out


def collinear(obj: np.ndarray, tol_m: float = 1e-6) -> bool:
    """All the target-plane points on one line (PnP and calibration need them spread in 2-D)."""
    xy = np.asarray(obj, dtype=np.float64)[:, :2]
    if len(xy) < 3:
        return True
    return bool(np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)[-1] < tol_m)
