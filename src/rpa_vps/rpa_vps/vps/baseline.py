"""The benchmark's two baselines: the thesis's pipeline and plain OpenCV done the tutorial's way.

:func:`thesis_pose` (the thesis, chapter 6): full-frame ``findChessboardCorners`` with
default flags, no undistortion, no subpixel refinement, and ``solvePnP`` with
``SOLVEPNP_ITERATIVE`` on the camera matrix alone (the distortion is ignored).
Translation only was used in the thesis; the rotation is returned too for completeness.

:func:`opencv_tutorial_pose` (the strong baseline, OpenCV's calibration and pose
tutorials): full-frame ``findChessboardCorners`` with its default flags
(``CALIB_CB_ADAPTIVE_THRESH | CALIB_CB_NORMALIZE_IMAGE``), ``cornerSubPix`` with a 5 px
window (``winSize = (5, 5)``, an 11 x 11 search; 30 iterations or 0.001 px), and
``solvePnP`` with ``SOLVEPNP_ITERATIVE`` given the distortion coefficients (it undistorts
the corners).

In both the corner order is fixed with the same convention as our pipeline
(:func:`rpa_vps.vps.detector.orient_corners`), so the comparison measures the method, not
a 180 deg labelling of a symmetric board.
"""

from __future__ import annotations

import cv2
import numpy as np
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_vps.vps.detector import orient_corners


def thesis_pose(gray: np.ndarray, target: ChessboardTarget, camera: CameraModel) -> Pose | None:
    """``T_target_in_cam`` as the thesis computed it, or None when the board was not found."""
    ok, c = cv2.findChessboardCorners(gray, target.pattern_size)
    if not ok:
        return None
    c = orient_corners(c.reshape(-1, 2).astype(np.float64), target, gray)
    ok, rvec, tvec = cv2.solvePnP(target.object_points, c, camera.K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    return Pose.from_rvec_tvec(rvec, tvec)


TUTORIAL_SUBPIX_WIN = (5, 5)
TUTORIAL_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def opencv_tutorial_pose(gray: np.ndarray, target: ChessboardTarget, camera: CameraModel) -> Pose | None:
    """``T_target_in_cam`` by plain OpenCV as its tutorials do it, or None when the board was not found."""
    ok, c = cv2.findChessboardCorners(gray, target.pattern_size,
                                      flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    c = cv2.cornerSubPix(gray, c, TUTORIAL_SUBPIX_WIN, (-1, -1), TUTORIAL_SUBPIX_CRITERIA)
    c = orient_corners(c.reshape(-1, 2).astype(np.float64), target, gray)
    ok, rvec, tvec = cv2.solvePnP(target.object_points, c, camera.K, camera.D, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    return Pose.from_rvec_tvec(rvec, tvec)
