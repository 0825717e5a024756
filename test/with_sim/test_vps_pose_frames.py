"""Frame conventions: a known geometry gives known message values (position and orientation).

The expected values are derived by hand in each test from the definitions in docs/vps.md
(target frame = OpenCV object frame; board = centred, x kept, y and z flipped; map = board
by default; camera looking down with image top = vehicle front), not from the code's chain.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import matrix_from_euler_zyx, so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, pose_from_xyz_rpy_deg
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, CAMERA_FORWARD_RPY_DEG, propagation_jacobian

# 8 x 5 inner corners: not symmetric under a half turn, so the corner order (and the yaw) is
# fixed by the colours; the 7 x 5 thesis board's 180 deg ambiguity is tested in test_vps_track_detector.py
BOARD = ChessboardTarget(8, 5, 0.028)
CX, CY = 3.5 * 0.028, 2 * 0.028  # centre of the inner-corner grid in the target frame
CAMERA = CameraModel.from_fov(800, 450, 70.0, D=(-0.2, 0.05, 0.0, 0.0, 0.0))
VEHICLE_TOL_M = 0.012  # ~0.5 deg of board rotation error at 1 m, well below any convention error
DOWN = pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG)


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, BOARD, effects=Effects(noise_sigma_dn=1.0, seed=1), supersampling=2)


def run(sim, T_target_in_cam: Pose, chain: FrameChain):
    pipe = VpsPipeline(BOARD, chain)
    gray = cv2.cvtColor(sim.frame_at_pose(T_target_in_cam).image, cv2.COLOR_BGR2GRAY)
    res = pipe.process(gray, CAMERA, 0.0)
    assert res.detected, res.rejected_reason
    return res


def test_camera_in_front_of_board_gives_identity_orientation(sim):
    """Camera axes = target axes, 0.9 m in front of the board's centre: target origin at (-cx, -cy, 0.9)."""
    from rpa_vps.vps_node import pose_stamped

    res = run(sim, Pose(np.eye(3), [-CX, -CY, 0.9]), FrameChain(BOARD, DOWN))
    msg = pose_stamped(res.target_in_cam, _stamp(), "cam")
    p, q = msg.pose.position, msg.pose.orientation
    assert (p.x, p.y, p.z) == pytest.approx((-CX, -CY, 0.9), abs=2e-3)
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0, 0, 0, 1), abs=5e-3)
    assert msg.header.frame_id == "cam"


@pytest.mark.parametrize("px, py, h", [(0.0, 0.0, 1.0), (0.12, -0.08, 0.8)])
def test_down_camera_over_board_yaw_zero(sim, px, py, h):
    """Vehicle level at (px, py, h) in map, facing map +x (yaw 0), camera looking down.

    Camera axes in map: x_cam = vehicle right = -y_map, y_cam = image down = vehicle back = -x_map,
    z_cam = -z_map. Target axes in map: x_t = x_map, y_t = -y_map, z_t = -z_map, origin at
    map (-cx, +cy, 0). So R_target_in_cam has columns x_t -> (0,-1,0), y_t -> (1,0,0), z_t -> (0,0,1)
    and the target origin, at (-cx - px, cy - py, -h) from the camera in map, is at
    (py - cy, px + cx, h) in the camera.
    """
    from rpa_vps.vps_node import pose_cov_stamped, pose_stamped

    R = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    res = run(sim, Pose(R, [py - CY, px + CX, h]), FrameChain(BOARD, DOWN))
    msg = pose_stamped(res.vehicle_in_map, _stamp(), "map")
    p, q = msg.pose.position, msg.pose.orientation
    # the vehicle position carries the (weakly observed) board rotation times the 1 m lever arm
    assert (p.x, p.y, p.z) == pytest.approx((px, py, h), abs=VEHICLE_TOL_M)
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0, 0, 0, 1), abs=5e-3)
    cov_msg = pose_cov_stamped(res.vehicle_in_map, res.vehicle_cov, _stamp(), "map")
    cov = np.array(cov_msg.pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(cov, res.vehicle_cov)
    assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)


def test_down_camera_yaw_ninety_and_board_offset(sim):
    """Facing map +y (yaw 90 deg): x_cam = +x_map, y_cam = -y_map, z_cam = -z_map, so R_target_in_cam = I.

    With the board's centre placed at map (1, 2, 0) and the vehicle 1 m above map (1.05, 1.95),
    the target origin (map (1 - cx, 2 + cy, 0)), at (-cx - 0.05, cy + 0.05, -1) from the camera in map,
    is at (-cx - 0.05, -cy - 0.05, 1.0) in the camera.
    """
    chain = FrameChain(BOARD, DOWN, pose_from_xyz_rpy_deg((1.0, 2.0, 0.0), (0, 0, 0)))
    res = run(sim, Pose(np.eye(3), [-CX - 0.05, -CY - 0.05, 1.0]), chain)
    T = res.vehicle_in_map
    assert T.t == pytest.approx((1.05, 1.95, 1.0), abs=VEHICLE_TOL_M)
    s = math.sqrt(0.5)
    q = T.to_quaternion()
    assert q == pytest.approx((0, 0, s, s), abs=5e-3)


def test_forward_camera_and_wall_board():
    """The thesis rig: a forward camera (image up = vehicle up) facing a wall board 2 m ahead.

    The vehicle looks along map +y at a board on a wall at y = 3 m. The board frame's z (out of
    the face) must point back along -y_map, its y (up the wall, = -target y) along +z_map, so its
    x = y x z = +x_map (the viewer's right): columns [x, z, -y] of the map = roll +90 deg.
    Pure geometry (no render): the camera sees the board's centre straight ahead.
    """
    fwd = pose_from_xyz_rpy_deg((0.1, 0.0, 0.05), CAMERA_FORWARD_RPY_DEG)
    board_in_map = pose_from_xyz_rpy_deg((0.0, 3.0, 1.5), (90.0, 0.0, 0.0))
    chain = FrameChain(BOARD, fwd, board_in_map)
    # by hand: board z (face normal) must point back at the vehicle, i.e. along -y_map
    assert (board_in_map.R @ [0, 0, 1]).tolist() == pytest.approx((0, -1, 0), abs=1e-12)
    # vehicle at map (0, 1, 1.45) facing +y (yaw 90): camera 0.1 m ahead, 0.05 m up -> (0, 1.1, 1.5)
    base = Pose(matrix_from_euler_zyx(0, 0, math.pi / 2), [0.0, 1.0, 1.45])
    cam_in_map = base @ fwd
    assert cam_in_map.t == pytest.approx((0.0, 1.1, 1.5), abs=1e-12)
    assert (cam_in_map.R @ [0, 0, 1]).tolist() == pytest.approx((0, 1, 0), abs=1e-12)  # optical axis along +y
    T_target_in_cam = cam_in_map.inverse() @ board_in_map @ _target_in_board()
    # the board's centre is 1.9 m straight ahead on the optical axis
    assert T_target_in_cam.apply(BOARD.center) == pytest.approx((0, 0, 1.9), abs=1e-12)
    back = chain.vehicle(T_target_in_cam)
    assert back.t == pytest.approx(base.t, abs=1e-12)
    assert back.rotation_angle_to(base) == pytest.approx(0.0, abs=1e-9)


def test_covariance_propagation_matches_monte_carlo():
    """Sampling the target-in-camera covariance and mapping each sample reproduces the vehicle covariance."""
    chain = FrameChain(BOARD, DOWN)
    T = Pose(so3_exp([0.1, -0.2, 0.3]), [0.05, -0.02, 2.5])
    A = np.diag([2e-4, 2e-4, 4e-3, 0.03, 0.03, 0.004])
    cov = A @ A
    out, cov_out = chain.vehicle_with_cov(T, cov)
    rng = np.random.default_rng(5)
    samples = rng.multivariate_normal(np.zeros(6), cov, size=4000)
    errs = []
    for d in samples:
        v = chain.vehicle(Pose(so3_exp(d[3:]) @ T.R, T.t + d[:3]))
        errs.append(np.concatenate([v.t - out.t, cv2.Rodrigues(v.R @ out.R.T)[0].ravel()]))
    sample_cov = np.cov(np.array(errs).T)
    np.testing.assert_allclose(np.sqrt(np.diag(sample_cov)), np.sqrt(np.diag(cov_out)), rtol=0.08)
    # a weakly observed rotation (0.03 rad) at 2.5 m becomes ~7.5 cm of vehicle position uncertainty,
    # far more than the 0.2 mm lateral uncertainty of the target in the camera
    assert math.sqrt(cov_out[0, 0]) > 0.05 and math.sqrt(cov_out[1, 1]) > 0.05
    J = propagation_jacobian(chain.vehicle, T)
    assert np.linalg.matrix_rank(J) == 6


def _target_in_board() -> Pose:
    # by hand from the definition: x kept, y and z flipped, origin at the grid centre
    return Pose(np.diag([1.0, -1.0, -1.0]), [-CX, CY, 0.0])


def _stamp():
    from builtin_interfaces.msg import Time

    return Time(sec=12, nanosec=345)
