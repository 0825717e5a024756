"""Calibration from ChArUco views: every view may show any part of the board.

A chessboard must be seen whole (the classic detector finds the complete grid or nothing); a
ChArUco board's corners are identified by the markers beside them, so views where the board
overflows the frame, the ones that put corners into the image's edges and corners where the
distortion is strongest, count too. Per view: the corners
(:class:`rpa_camera.charuco.CharucoFinder`) and their object points (the board's id table, what
``CharucoBoard.matchImagePoints`` returns for a single board); then ``cv2.calibrateCameraExtended``
on the per-view correspondences, with the same flags and model options as the chessboard's
(:class:`rpa_camera.calibration.solve.CalibrationConfig`, pinhole / plumb_bob).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from rpa_camera.calibration.detect import to_gray8
from rpa_camera.calibration.solve import _CRITERIA, HARD_MIN_VIEWS, STD_NAMES, CalibrationConfig
from rpa_camera.camera_model import CameraModel
from rpa_camera.charuco import CharucoFinder, collinear
from rpa_camera.errors import CalibrationError
from rpa_camera.target import CharucoTarget

MIN_VIEW_CORNERS = 6
"""A view with fewer corners (or all on one line) is not used: it constrains the intrinsics too little."""


@dataclass
class CharucoView:
    corners: np.ndarray
    """(N, 2) float64 pixels."""
    object_points: np.ndarray
    """(N, 3) the same corners on the board."""
    ids: np.ndarray
    """(N,) rows of the board's ``object_points``."""
    image_size: tuple[int, int]


@dataclass
class CharucoCalibration:
    camera: CameraModel
    rms: float
    view_errors_px: np.ndarray
    """RMS reprojection error per view (px)."""
    std: dict[str, float] | None


def find_charuco_corners(image: np.ndarray, board: CharucoTarget,
                         finder: CharucoFinder | None = None) -> CharucoView | None:
    """The ChArUco corners of ``image`` (mono or BGR), None with fewer than :data:`MIN_VIEW_CORNERS`."""
    gray = to_gray8(image)
    found = (finder or CharucoFinder(board)).find(gray)
    if found is None or len(found.rows) < MIN_VIEW_CORNERS:
        return None
    obj = board.object_points[found.rows]
    if collinear(obj):
        return None
    return CharucoView(found.corners, obj, found.rows, (gray.shape[1], gray.shape[0]))


def calibrate_charuco(views: Sequence[tuple[str, CharucoView]], board: CharucoTarget,
                      config: CalibrationConfig | None = None) -> CharucoCalibration:
    """Calibrate a pinhole / plumb_bob camera from ``(name, view)`` pairs; raises CalibrationError."""
    config = config or CalibrationConfig()
    if config.model != "pinhole":
        raise CalibrationError("ChArUco calibration supports the pinhole (plumb_bob) model only")
    if len(views) < HARD_MIN_VIEWS:
        raise CalibrationError(f"only {len(views)} ChArUco view(s); at least {HARD_MIN_VIEWS} are needed")
    sizes = {v.image_size for _, v in views}
    if len(sizes) > 1:
        raise CalibrationError(f"views of different image sizes: {sorted(sizes)}")
    size = next(iter(sizes))
    flags = ((cv2.CALIB_FIX_ASPECT_RATIO if config.fix_aspect_ratio else 0)
             | (cv2.CALIB_ZERO_TANGENT_DIST if config.zero_tangent_dist else 0)
             | (cv2.CALIB_FIX_K3 if config.fix_k3 else 0))
    objs = [v.object_points.astype(np.float32) for _, v in views]
    imgs = [v.corners.astype(np.float32).reshape(-1, 1, 2) for _, v in views]
    try:
        rms, K, D, rvecs, tvecs, std_int, _, _ = cv2.calibrateCameraExtended(
            objs, imgs, size, np.eye(3), np.zeros(5), flags=flags, criteria=_CRITERIA)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"the ChArUco calibration did not converge ({msg})") from None
    D = np.asarray(D, float).reshape(-1)[:5]
    errors = []
    for o, p, r, t in zip(objs, imgs, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, r, t, K, D)
        errors.append(math.sqrt(float(np.mean(np.sum((proj.reshape(-1, 2) - p.reshape(-1, 2)) ** 2, axis=1)))))
    camera = CameraModel(size[0], size[1], np.asarray(K, float), D, "plumb_bob", config.camera_name)
    std = dict(zip(STD_NAMES, (float(x) for x in np.asarray(std_int, float).reshape(-1)[:9]), strict=False))
    return CharucoCalibration(camera, float(rms), np.array(errors), std)
