"""The benchmark's baselines measure what they claim: the tutorial's OpenCV undistorts, the thesis's does not."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.sim import Effects, SimCamera
from rpa_camera.target import ChessboardTarget
from rpa_vps.vps import pose_error
from rpa_vps.vps.baseline import opencv_tutorial_pose, thesis_pose

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(800, 450, 70.0, D=(-0.25, 0.07, 0.0005, -0.0004, -0.01))


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, BOARD, effects=Effects(blur_sigma_px=0.6, noise_sigma_dn=2.0, jpeg_quality=85, seed=5),
                     supersampling=2)


def board_pose(distance_m: float, offset_xy, rvec) -> Pose:
    R = so3_exp(np.asarray(rvec, float))
    return Pose(R, np.array([offset_xy[0], offset_xy[1], distance_m]) - R @ BOARD.center)


def test_tutorial_pose_is_accurate_off_centre_where_the_thesis_pose_is_not(sim):
    """Towards the image corner k1 = -0.25 moves corners by pixels: the tutorial's pipeline, given the
    distortion, stays within millimetres of the render's truth; the thesis's, without it, is centimetres off."""
    tut, thesis = [], []
    for k, off in enumerate([(0.55, 0.28), (-0.55, 0.28), (0.55, -0.28), (-0.5, -0.25)]):
        truth = board_pose(1.0, off, (0.1, -0.1, 0.0))
        gray = cv2.cvtColor(sim.frame_at_pose(truth, t=k * 0.1).image, cv2.COLOR_BGR2GRAY)
        a, b = opencv_tutorial_pose(gray, BOARD, CAMERA), thesis_pose(gray, BOARD, CAMERA)
        assert a is not None and b is not None
        e = pose_error(a.R, a.t, truth.R, truth.t)
        assert np.degrees(np.linalg.norm(e[3:])) < 1.5  # same corner order as the truth (orient_corners)
        tut.append(np.linalg.norm(a.t - truth.t))
        thesis.append(np.linalg.norm(b.t - truth.t))
    assert max(tut) < 0.006, tut
    assert min(thesis) > 3 * max(tut), (tut, thesis)


def test_tutorial_pose_none_without_a_board():
    gray = np.random.default_rng(0).integers(0, 255, (450, 800), dtype=np.uint8)
    gray = cv2.GaussianBlur(gray, (0, 0), 6.0)
    assert opencv_tutorial_pose(gray, BOARD, CAMERA) is None
