"""Issue 21 item 3: the covariance's calibration term comes from the calibration's own uncertainty.

The reference is independent of the covariance's Jacobian algebra: a Monte Carlo over calibrations drawn
from the stated 1-sigma (fx, fy, cx, cy), each used to solve the same noise-free synthetic corners; the
scatter of the solved poses is what that calibration uncertainty does to the pose.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_vps.vps import pose_error
from rpa_vps.vps.pose import CovarianceModel, intrinsics_sigma, solve_pose

CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.08, 0.0, 0.0, 0.0))
BOARD = ChessboardTarget(7, 5, 0.028)
SIGMA = (1.5, 1.2, 2.0, 1.0)  # fx fy cx cy, px
# the calibration term alone: noise-free corners and no pixel-noise floor to speak of
ONLY_CALIB = CovarianceModel(sigma_floor_px=1e-6, noise_window=0)

FRAMES = {
    "face-on 1 m": Pose(so3_exp([0.02, -0.03, 0.2]), np.array([0.01, -0.02, 1.0]) - BOARD.center),
    "oblique 2 m": Pose(so3_exp([0.6, 0.1, -0.4]), np.array([0.10, 0.05, 2.0]) - BOARD.center),
    "face-on 3.5 m": Pose(so3_exp([-0.03, 0.02, 1.0]), np.array([-0.05, 0.08, 3.5]) - BOARD.center),
}


def _core(est) -> np.ndarray:
    """The covariance without the planar mixture term (the other IPPE mode's spread, a separate matter)."""
    return est.extra.get("cov_core", est.cov)


def _with_k(fx: float, fy: float, cx: float, cy: float) -> CameraModel:
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraModel(width=CAMERA.width, height=CAMERA.height, K=K, D=CAMERA.D.copy())


def _monte_carlo(truth: Pose, sigma: tuple, n: int, seed: int) -> tuple[np.ndarray, list]:
    px = CAMERA.project(truth.apply(BOARD.object_points))
    rng = np.random.default_rng(seed)
    errs, ests = [], []
    k0 = np.array([CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy])
    for _ in range(n):
        cam = _with_k(*(k0 + rng.normal(0.0, 1.0, 4) * np.asarray(sigma)))
        model = replace(ONLY_CALIB, intrinsics_sigma_px=sigma)
        est = solve_pose(BOARD.object_points, px, cam, cov_model=model)
        errs.append(pose_error(est.R, est.t, truth.R, truth.t))
        ests.append(est)
    return np.array(errs), ests


@pytest.mark.parametrize("frame", list(FRAMES))
def test_the_covariance_matches_a_monte_carlo_over_the_calibration(frame):
    truth = FRAMES[frame]
    errs, ests = _monte_carlo(truth, SIGMA, 400, seed=1)
    mc = np.cov(errs.T)
    pred = np.mean([_core(e) for e in ests], axis=0)
    _assert_like(pred, mc, tol=0.2 if frame.startswith("face-on") else 0.15)


def _assert_like(pred: np.ndarray, mc: np.ndarray, tol: float) -> None:
    """Every standard deviation that matters (>= 10 % of the largest of its block, position or rotation)
    within ``tol`` of the Monte Carlo's; 300-400 draws give ~4 % sampling error. Face-on the tilts are
    weakly observed and the pose is no longer linear in the intrinsics over the draws, hence the wider
    ``tol`` there. (The yaw about the optical axis hardly moves with fx fy cx cy: ~1 % of the tilts'.)"""
    sd_p, sd_m = np.sqrt(np.diag(pred)), np.sqrt(np.diag(mc))
    for block in (slice(0, 3), slice(3, 6)):
        sel = sd_m[block] >= 0.1 * sd_m[block].max()
        ratio = sd_p[block][sel] / sd_m[block][sel]
        assert np.all(np.abs(ratio - 1.0) < tol), (ratio, sd_p, sd_m)


def test_the_covariance_scales_with_the_calibration_uncertainty_it_is_given():
    truth = FRAMES["oblique 2 m"]
    px = CAMERA.project(truth.apply(BOARD.object_points))

    def cov(sigma):
        model = replace(ONLY_CALIB, intrinsics_sigma_px=sigma)
        return _core(solve_pose(BOARD.object_points, px, CAMERA, cov_model=model))

    c1, c3 = cov(SIGMA), cov(tuple(3 * s for s in SIGMA))
    np.testing.assert_allclose(c3, 9 * c1, rtol=1e-6, atol=1e-15)
    # an exact model (the simulator's true camera) adds nothing: what is left is the ~1e-6 px pixel floor
    c0 = cov((0.0, 0.0, 0.0, 0.0))
    assert np.all(np.diag(c0) < 1e-8 * np.diag(c1))
    # the Monte Carlo agrees at 3x too, so it is the stated uncertainty that scales the term, not a constant
    errs, _ = _monte_carlo(truth, tuple(3 * s for s in SIGMA), 300, seed=2)
    _assert_like(c3, np.cov(errs.T), tol=0.15)


def test_without_the_calibrations_own_sigma_the_fixed_fallback_applies():
    fallback = CovarianceModel(focal_sigma_rel=0.002, principal_sigma_px=0.3)
    np.testing.assert_allclose(intrinsics_sigma(CAMERA, fallback),
                               [0.002 * CAMERA.fx, 0.002 * CAMERA.fy, 0.3, 0.3])
    own = replace(fallback, intrinsics_sigma_px=SIGMA)
    np.testing.assert_allclose(intrinsics_sigma(CAMERA, own), SIGMA)  # the calibration's own wins
    truth = FRAMES["face-on 1 m"]
    px = CAMERA.project(truth.apply(BOARD.object_points))
    same = replace(ONLY_CALIB, intrinsics_sigma_px=(0.002 * CAMERA.fx, 0.002 * CAMERA.fy, 0.3, 0.3))
    via_fallback = replace(ONLY_CALIB, focal_sigma_rel=0.002, principal_sigma_px=0.3)
    np.testing.assert_allclose(_core(solve_pose(BOARD.object_points, px, CAMERA, cov_model=same)),
                               _core(solve_pose(BOARD.object_points, px, CAMERA, cov_model=via_fallback)), rtol=1e-9)
