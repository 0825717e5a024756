"""The thesis's pipeline (chapter 6), kept as the benchmark's baseline.

Full-frame ``findChessboardCorners`` with default flags, no undistortion, no subpixel
refinement, and ``solvePnP`` with ``SOLVEPNP_ITERATIVE`` on the camera matrix alone (the
distortion is ignored). Translation only was used in the thesis; the rotation is
returned too for completeness. The corner order is fixed with the same convention as
our pipeline (:func:`rpa_vps.vps.detector.orient_corners`), so the comparison measures
the method, not a 180 deg labelling of a symmetric board.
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
