"""Attitude-aided pose (rpa_vps.vps.aiding): the solve against known poses, the prior's pull, yaw
freedom, the attitude buffer (slerp against so3_exp), Imu field parsing, and the pipeline's
fallbacks (missing, stale, inconsistent) on rendered frames."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import euler_zyx_from_matrix, quaternion_from_matrix, rotation_angle, so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, nees, pose_error, pose_from_xyz_rpy_deg, solve_pose
from rpa_vps.vps.aiding import (
    AidingGeometry,
    AidingState,
    Attitude,
    AttitudeBuffer,
    _tilt_jacobian,
    attitude_from_imu,
    solve_pose_aided,
    tilt_consistency,
    tilt_residual,
)
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG

BOARD = ChessboardTarget(7, 5, 0.028)
CAM = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.07, 0.0, 0.0, 0.0))
CHAIN = FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG))  # level pad, camera down
GEOM = AidingGeometry(CHAIN.T_target_in_map.R, CHAIN.T_base_in_cam.R, tilt_sigma_rad=0.0)
DEG = math.radians(1.0)


def face_on(rng: np.random.Generator, d: float) -> Pose:
    """T_target_in_cam for a camera d above the pad's centre, tilted a little."""
    T_cam_in_target = Pose(so3_exp(rng.normal(0, 0.03, 3)), BOARD.center + np.array([0.04, -0.03, -d]))
    return T_cam_in_target.inverse()


def corners(truth: Pose, rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    return CAM.project(truth.apply(BOARD.object_points)) + rng.normal(0, sigma_px, (len(BOARD.object_points), 2))


def attitude_of(R_base_in_map: np.ndarray, sigma_rad: float, stamp_s: float = 0.0) -> Attitude:
    return Attitude(stamp_s, quaternion_from_matrix(R_base_in_map), np.eye(2) * sigma_rad ** 2)


def aided(px: np.ndarray, att: Attitude, geom: AidingGeometry = GEOM):
    est = solve_pose(BOARD.object_points, px, CAM)
    alt = est.extra.get("alternative")
    return est, solve_pose_aided(BOARD.object_points, px, CAM, est, geom, att, starts=[alt] if alt else None)


def test_aided_vehicle_position_beats_unaided_face_on_at_range_against_the_known_pose():
    rng = np.random.default_rng(3)
    d, err_u, err_a, nees_a = 3.0, [], [], []
    for _ in range(40):
        truth = face_on(rng, d)
        px = corners(truth, rng, 0.15)
        vt = CHAIN.vehicle(truth)
        noisy = so3_exp([*rng.normal(0, 0.5 * DEG, 2), 0.0]) @ vt.R
        est, a = aided(px, attitude_of(noisy, 0.5 * DEG))
        for e, out in ((est, err_u), (a, err_a)):
            v = CHAIN.vehicle(Pose(e.R, e.t))
            out.append(np.linalg.norm(v.t - vt.t) / d)
        nees_a.append(nees(pose_error(a.R, a.t, truth.R, truth.t), a.cov))
    # 0.5 deg of attitude noise at 3 m moves the camera about 1.25 * 0.5 deg * 3 m (a 2-D Gaussian's mean norm)
    floor = 1.25 * 0.5 * DEG
    assert np.mean(err_a) < 1.5 * floor, (np.mean(err_a), floor)
    assert np.mean(err_a) < np.mean(err_u) / 3, (np.mean(err_a), np.mean(err_u))
    assert 0.5 < np.mean(nees_a) / 6 < 2.0


def test_a_tight_prior_pulls_the_tilt_onto_the_attitude_and_a_loose_one_leaves_the_image_alone():
    rng = np.random.default_rng(5)
    truth = face_on(rng, 2.0)
    px = corners(truth, rng, 0.1)
    vt = CHAIN.vehicle(truth)
    off = so3_exp([0.3 * DEG, -0.2 * DEG, 0.0]) @ vt.R  # an attitude 0.36 deg off the truth
    est, tight = aided(px, attitude_of(off, 0.001 * DEG))
    r_tight = tilt_residual(GEOM, tight.R, attitude_of(off, 1.0))
    assert np.degrees(np.linalg.norm(r_tight)) < 0.005
    # base_link's roll and pitch are the attitude's
    rb = euler_zyx_from_matrix(GEOM.base_in_map(tight.R))
    ro = euler_zyx_from_matrix(off)
    assert abs(rb[0] - ro[0]) < 0.01 * DEG and abs(rb[1] - ro[1]) < 0.01 * DEG
    # the unaided tilt was not already there
    assert np.degrees(np.linalg.norm(tilt_residual(GEOM, est.R, attitude_of(off, 1.0)))) > 0.05
    _, loose = aided(px, attitude_of(off, 60.0 * DEG))
    assert rotation_angle(loose.R, est.R) < 0.01 * DEG
    assert np.linalg.norm(loose.t - est.t) < 1e-5
    # the tight prior's covariance says the tilt is known: its tilt block is the prior's size
    assert np.sqrt(tight.cov[3, 3]) < 0.05 * DEG and np.sqrt(est.cov[3, 3]) > 0.1 * DEG


def test_an_anisotropic_attitude_covariance_constrains_its_own_axis():
    """Tight about the world's x axis, loose about y: the x tilt follows the attitude, the y tilt
    stays the image's (an oblique view, where the image's two tilt errors are nearly uncorrelated)."""
    rng = np.random.default_rng(12)
    T_cam_in_target = Pose(so3_exp([0.25, -0.1, 0.2]), BOARD.center + np.array([-0.3, 0.2, -1.2]))
    truth = T_cam_in_target.inverse()  # oblique: one planar mode, a near-linear problem
    px = corners(truth, rng, 0.1)
    vt = CHAIN.vehicle(truth)
    off = so3_exp([0.4 * DEG, 0.4 * DEG, 0.0]) @ vt.R
    att = Attitude(0.0, quaternion_from_matrix(off), np.diag([(0.001 * DEG) ** 2, (60 * DEG) ** 2]))
    est, a = aided(px, att)
    r_a, r_u = tilt_residual(GEOM, a.R, att), tilt_residual(GEOM, est.R, att)
    assert abs(r_a[0]) < 0.005 * DEG < 0.05 * DEG < abs(r_u[0])
    assert abs(r_u[0]) > 0.3 * DEG and abs(r_a[1] - r_u[1]) < 0.02 * abs(r_u[0])


def test_tilt_jacobian_matches_central_differences():
    rng = np.random.default_rng(4)
    truth = face_on(rng, 1.5)
    att = attitude_of(so3_exp([0.01, -0.02, 0.5]) @ CHAIN.vehicle(truth).R, DEG)
    geom = AidingGeometry(so3_exp([0.1, 0.2, -0.3]) @ CHAIN.T_target_in_map.R, CHAIN.T_base_in_cam.R)
    J = _tilt_jacobian(geom, truth.R, att)
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-6
        num = (tilt_residual(geom, so3_exp(d) @ truth.R, att) - tilt_residual(geom, so3_exp(-d) @ truth.R, att)) / 2e-6
        np.testing.assert_allclose(J[:, 3 + k], num, atol=1e-8)
    assert not np.any(J[:, :3])


def test_the_prior_leaves_yaw_free():
    rng = np.random.default_rng(8)
    truth = face_on(rng, 2.5)
    px = corners(truth, rng, 0.1)
    vt = CHAIN.vehicle(truth)
    _, a0 = aided(px, attitude_of(vt.R, 0.2 * DEG))
    _, a1 = aided(px, attitude_of(so3_exp([0.0, 0.0, math.radians(40.0)]) @ vt.R, 0.2 * DEG))
    assert rotation_angle(a0.R, a1.R) < 1e-6
    assert np.linalg.norm(a0.t - a1.t) < 1e-7


def test_tilt_consistency_is_chi_square_with_both_covariances():
    rng = np.random.default_rng(9)
    truth = face_on(rng, 1.0)
    px = corners(truth, rng, 0.1)
    est = solve_pose(BOARD.object_points, px, CAM)
    vt = CHAIN.vehicle(truth)
    assert tilt_consistency(GEOM, est, attitude_of(vt.R, 0.5 * DEG)) < 13.8
    assert tilt_consistency(GEOM, est, attitude_of(so3_exp([10 * DEG, 0, 0]) @ vt.R, 0.5 * DEG)) > 100


def test_attitude_buffer_interpolates_by_slerp_and_says_missing_and_stale():
    buf = AttitudeBuffer()
    assert buf.at(1.0, 0.05) == (None, AidingState.MISSING)
    for k, t in enumerate((1.0, 1.02, 1.04)):
        buf.add(attitude_of(so3_exp([math.radians(10.0 * k), 0, 0]), (0.1 + 0.1 * k) * DEG, t))
    att, state = buf.at(1.01, 0.05)
    assert state == AidingState.AIDED
    assert rotation_angle(att.R, so3_exp([math.radians(5.0), 0, 0])) < 1e-9
    assert att.tilt_cov[0, 0] == pytest.approx(0.5 * ((0.1 * DEG) ** 2 + (0.2 * DEG) ** 2))
    att, state = buf.at(1.07, 0.05)  # past the newest by 30 ms: the newest one, held
    assert state == AidingState.AIDED and rotation_angle(att.R, so3_exp([math.radians(20.0), 0, 0])) < 1e-9
    assert buf.at(1.2, 0.05) == (None, AidingState.STALE)
    assert buf.at(0.5, 0.05) == (None, AidingState.STALE)
    buf.add(attitude_of(so3_exp([math.radians(-10.0), 0, 0]), DEG, 0.98))  # out of order: in place
    att, _ = buf.at(0.99, 0.05)
    assert rotation_angle(att.R, so3_exp([math.radians(-5.0), 0, 0])) < 1e-9


def test_imu_fields_no_orientation_unknown_covariance_and_bad_input():
    q = [0.0, 0.0, 0.0, 1.0]
    assert attitude_from_imu(1.0, q, [-1.0] + [0.0] * 8, DEG) is None
    a = attitude_from_imu(1.0, q, [0.0] * 9, 2 * DEG)
    np.testing.assert_allclose(a.tilt_cov, np.eye(2) * (2 * DEG) ** 2)
    a = attitude_from_imu(1.0, q, [1e-4, 2e-5, 0, 2e-5, 3e-4, 0, 0, 0, 9.0], DEG)
    np.testing.assert_allclose(a.tilt_cov, [[1e-4, 2e-5], [2e-5, 3e-4]])
    with pytest.raises(ValueError, match="unit quaternion"):
        attitude_from_imu(1.0, [0.0, 0.0, 0.0, 0.5], [0.0] * 9, DEG)
    with pytest.raises(ValueError, match="unit quaternion"):
        attitude_from_imu(1.0, [math.nan, 0.0, 0.0, 1.0], [0.0] * 9, DEG)
    with pytest.raises(ValueError, match="positive definite"):
        attitude_from_imu(1.0, q, [1e-4, 0, 0, 0, -1e-4, 0, 0, 0, 0], DEG)


@pytest.fixture(scope="module")
def rendered():
    """One rendered frame of the pad from 2.5 m, with its truth."""
    cam = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.07, 0.0, 0.0, 0.0))
    truth = face_on(np.random.default_rng(11), 2.5)
    sim = SimCamera(cam, BOARD, effects=Effects(blur_sigma_px=0.6, noise_sigma_dn=1.5, seed=2), supersampling=1)
    return cam, truth, cv2.cvtColor(sim.frame_at_pose(truth).image, cv2.COLOR_BGR2GRAY)


def test_pipeline_aids_and_falls_back_saying_why(rendered):
    cam, truth, gray = rendered
    vt = CHAIN.vehicle(truth)
    pipe = VpsPipeline(BOARD, CHAIN)
    unaided = pipe.process(gray, cam, 1.0)
    assert unaided.detected and unaided.aiding == AidingState.OFF
    buf = AttitudeBuffer()
    buf.add(attitude_of(vt.R, 0.3 * DEG, 2.0))
    cases = {AidingState.AIDED: buf.at(2.0, 0.05), AidingState.STALE: buf.at(2.5, 0.05),
             AidingState.MISSING: AttitudeBuffer().at(2.0, 0.05),
             AidingState.INCONSISTENT: (attitude_of(so3_exp([8 * DEG, 0, 0]) @ vt.R, 0.3 * DEG), AidingState.AIDED)}
    for want, attitude in cases.items():
        pipe.reset()
        res = pipe.process(gray, cam, 2.0, attitude=attitude)
        assert res.detected, want
        assert res.aiding == want, (want, res.aiding, res.aiding_detail)
        if want == AidingState.AIDED:
            e_a = np.linalg.norm(res.vehicle_in_map.t - vt.t)
            assert e_a < np.linalg.norm(unaided.vehicle_in_map.t - vt.t)
            assert e_a < 0.01 * 2.5
        else:  # the unaided pose, unchanged
            np.testing.assert_allclose(res.vehicle_in_map.t, unaided.vehicle_in_map.t, atol=1e-9)
    assert "chi2" in res.aiding_detail
