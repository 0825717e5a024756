"""Pose accuracy and covariance honesty of the VPS core, on renders with exact ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import ChessboardDetector, CovarianceModel, nees, orient_corners, pose_error, solve_pose
from rpa_vps.vps.baseline import opencv_tutorial_pose, thesis_pose
from rpa_vps.vps.pose import reprojection_jacobian

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(800, 450, 70.0, D=(-0.25, 0.07, 0.0005, -0.0004, -0.01))


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, BOARD, effects=Effects(blur_sigma_px=0.6, noise_sigma_dn=2.0, jpeg_quality=85, seed=3),
                     supersampling=2)


def board_pose(distance_m: float, offset_xy=(0.0, 0.0), rvec=(0.0, 0.0, 0.0)) -> Pose:
    """The board's centre at ``(offset, distance)`` in the camera frame, turned by ``rvec``."""
    R = so3_exp(np.asarray(rvec, float))
    centre = np.array([offset_xy[0], offset_xy[1], distance_m])
    return Pose(R, centre - R @ BOARD.center)


def estimate(frame, camera: CameraModel = CAMERA):
    gray = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
    det = ChessboardDetector(BOARD).detect(gray)
    assert det is not None, "board not detected"
    corners = orient_corners(det.corners, BOARD, gray)
    return solve_pose(BOARD.object_points, corners, camera), gray


@pytest.mark.parametrize("distance_m", [0.5, 1.0, 1.5, 2.0])
def test_translation_and_rotation_error_small_across_range(sim, distance_m):
    errs, rots = [], []
    for k, (rel, rv) in enumerate([((0.0, 0.0), (0.3, 0.0, 0.0)), ((0.15, -0.08), (0.0, -0.4, 0.1)),
                                   ((-0.2, 0.1), (0.25, 0.25, -0.2)), ((0.05, 0.05), (-0.35, 0.2, 1.2))]):
        truth = board_pose(distance_m, np.asarray(rel) * distance_m, rv)
        est, _ = estimate(sim.frame_at_pose(truth, t=k * 0.1))
        e = pose_error(est.R, est.t, truth.R, truth.t)
        errs.append(np.linalg.norm(e[:3]) / np.linalg.norm(truth.t))
        rots.append(math.degrees(np.linalg.norm(e[3:])))
    # target-in-camera translation: well under the 1 %-of-range goal
    assert max(errs) < 0.004, errs
    assert max(rots) < 1.5, rots


def test_undistortion_beats_the_thesis_pipeline_off_centre(sim):
    """Towards the image corner k1 = -0.25 moves corners by pixels; ignoring it costs centimetres."""
    ours, base = [], []
    for k, off in enumerate([(0.55, 0.28), (-0.55, 0.28), (0.55, -0.28), (-0.5, -0.25)]):
        truth = board_pose(1.0, off, (0.1, -0.1, 0.0))
        frame = sim.frame_at_pose(truth, t=k * 0.1)
        est, gray = estimate(frame)
        b = thesis_pose(gray, BOARD, CAMERA)
        assert b is not None
        ours.append(np.linalg.norm(est.t - truth.t))
        base.append(np.linalg.norm(b.t - truth.t))
    assert max(ours) < 0.004
    assert min(base) > 5 * max(ours), (ours, base)


def test_tutorial_baseline_is_accurate_off_centre_where_the_thesis_pose_is_not(sim):
    """The benchmark's strong baseline (OpenCV the tutorial's way) measures what it claims: given the
    distortion it stays within millimetres of the render's truth off-centre, where the thesis's, without
    it, is centimetres off; and it keeps the target's corner order (same rotation as the truth)."""
    tut, thesis = [], []
    for k, off in enumerate([(0.55, 0.28), (-0.55, 0.28), (0.55, -0.28), (-0.5, -0.25)]):
        truth = board_pose(1.0, off, (0.1, -0.1, 0.0))
        gray = cv2.cvtColor(sim.frame_at_pose(truth, t=k * 0.1).image, cv2.COLOR_BGR2GRAY)
        a, b = opencv_tutorial_pose(gray, BOARD, CAMERA), thesis_pose(gray, BOARD, CAMERA)
        assert a is not None and b is not None
        e = pose_error(a.R, a.t, truth.R, truth.t)
        assert math.degrees(np.linalg.norm(e[3:])) < 1.5
        tut.append(np.linalg.norm(a.t - truth.t))
        thesis.append(np.linalg.norm(b.t - truth.t))
    assert max(tut) < 0.006, tut
    assert min(thesis) > 3 * max(tut), (tut, thesis)


def test_tutorial_baseline_none_without_a_board():
    gray = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (450, 800), dtype=np.uint8), (0, 0), 6.0)
    assert opencv_tutorial_pose(gray, BOARD, CAMERA) is None


def test_jacobian_matches_finite_differences():
    R, t = so3_exp([0.2, -0.3, 0.1]), np.array([0.1, -0.05, 1.2])
    obj = BOARD.object_points
    _, J, _ = reprojection_jacobian(obj, R, t, CAMERA)
    eps = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        p1 = CAMERA.project((obj @ (so3_exp(d[3:]) @ R).T) + t + d[:3])
        p0 = CAMERA.project((obj @ (so3_exp(-d[3:]) @ R).T) + t - d[:3])
        np.testing.assert_allclose(J[:, k], ((p1 - p0) / (2 * eps)).reshape(-1), rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("distance_m, rvec", [(0.8, (0.4, -0.3, 0.1)), (1.5, (0.6, 0.4, 0.0))])
def test_covariance_matches_monte_carlo(distance_m, rvec):
    """Independent reference: the scatter of estimates from corners with known Gaussian noise."""
    truth = board_pose(distance_m, (0.05, -0.03), rvec)
    clean = CAMERA.project(truth.apply(BOARD.object_points))
    rng = np.random.default_rng(7)
    sigma = 0.3
    errs, covs = [], []
    for _ in range(300):
        est = solve_pose(BOARD.object_points, clean + rng.normal(0, sigma, clean.shape), CAMERA,
                         cov_model=CovarianceModel(sigma_floor_px=0.0, focal_sigma_rel=0.0, principal_sigma_px=0.0))
        errs.append(pose_error(est.R, est.t, truth.R, truth.t))
        covs.append(est.cov)
    errs = np.array(errs)
    sample = np.cov(errs.T)
    predicted = np.mean(covs, axis=0)
    ratio = np.diag(sample) / np.diag(predicted)
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio
    mean_nees = np.mean([nees(e, c) for e, c in zip(errs, covs, strict=True)])
    assert 4.5 < mean_nees < 8.0, mean_nees


def test_nees_on_rendered_hover_is_consistent(sim):
    """Renders with blur, noise and JPEG, seen through a camera model with calibration errors of
    the size the default covariance model assumes (0.1 % focal, 0.1 px principal point): the
    published covariance must neither over- nor under-state the error."""
    K = CAMERA.K.copy()
    K[0, 0] *= 1.001
    K[1, 1] *= 1.0007
    K[0, 2] += 0.08
    K[1, 2] -= 0.1
    calibrated = CameraModel(CAMERA.width, CAMERA.height, K, CAMERA.D)
    values = []
    rng = np.random.default_rng(11)
    for k in range(40):
        d = 0.6 + 1.4 * k / 39
        rv = rng.normal(0, 0.25, 3)
        off = rng.uniform(-0.25, 0.25, 2) * d
        truth = board_pose(d, off, rv)
        est, _ = estimate(sim.frame_at_pose(truth, t=k * 0.05), calibrated)
        values.append(nees(pose_error(est.R, est.t, truth.R, truth.t), est.cov))
    mean = float(np.mean(values))
    assert 3.0 <= mean <= 12.0, (mean, np.round(values, 1))
