"""Pose / quaternion helpers and the chessboard target's geometry, against OpenCV and hand values."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.errors import GeometryError
from rpa_common.geometry import Pose, interpolate, look_at
from rpa_common.rotations import matrix_from_quaternion, quaternion_from_matrix, slerp

from rpa_camera.errors import TargetError
from rpa_camera.target import ChessboardTarget

RNG = np.random.default_rng(7)


def random_pose() -> Pose:
    return Pose.from_rvec_tvec(RNG.normal(size=3), RNG.normal(size=3))


def test_pose_compose_inverse_apply_against_4x4_matrices():
    a, b = random_pose(), random_pose()
    pts = RNG.normal(size=(5, 3))
    Tab = a.as_matrix() @ b.as_matrix()
    np.testing.assert_allclose((a @ b).as_matrix(), Tab, atol=1e-12)
    np.testing.assert_allclose(a.inverse().as_matrix(), np.linalg.inv(a.as_matrix()), atol=1e-12)
    homog = np.column_stack([pts, np.ones(5)]) @ a.as_matrix().T
    np.testing.assert_allclose(a.apply(pts), homog[:, :3], atol=1e-12)
    np.testing.assert_allclose((a @ a.inverse()).as_matrix(), np.eye(4), atol=1e-12)


def test_rvec_round_trip_and_from_matrix():
    rvec = np.array([0.3, -0.2, 1.1])
    p = Pose.from_rvec_tvec(rvec, [1, 2, 3])
    np.testing.assert_allclose(p.rvec, rvec, atol=1e-12)
    np.testing.assert_allclose(Pose.from_matrix(p.as_matrix()).R, p.R)


def test_quaternion_hand_values_and_round_trip():
    # 90 deg about z: (0, 0, sin45, cos45); x -> y
    q = quaternion_from_matrix(cv2.Rodrigues(np.array([0.0, 0.0, math.pi / 2]))[0])
    np.testing.assert_allclose(q, [0, 0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    for _ in range(50):  # every branch of Shepperd's method
        p = random_pose()
        q = p.to_quaternion()
        assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(matrix_from_quaternion(q), p.R, atol=1e-10)
    # 180 deg about x (trace -1 branch)
    np.testing.assert_allclose(np.abs(quaternion_from_matrix(np.diag([1.0, -1.0, -1.0]))), [1, 0, 0, 0], atol=1e-12)


def test_slerp_halfway_and_shortest_arc():
    q0 = [0, 0, 0, 1]
    q1 = Pose(cv2.Rodrigues(np.array([0.0, 0.0, math.radians(80)]))[0]).to_quaternion()
    half = matrix_from_quaternion(slerp(q0, q1, 0.5))
    np.testing.assert_allclose(cv2.Rodrigues(half)[0].ravel(), [0, 0, math.radians(40)], atol=1e-12)
    # -q1 is the same rotation: slerp must take the short way, not 360-80
    half_neg = matrix_from_quaternion(slerp(q0, -np.asarray(q1), 0.5))
    np.testing.assert_allclose(half_neg, half, atol=1e-12)
    a, b = random_pose(), random_pose()
    mid = interpolate(a, b, 0.25)
    np.testing.assert_allclose(mid.t, 0.75 * a.t + 0.25 * b.t)
    assert mid.rotation_angle_to(a) == pytest.approx(0.25 * a.rotation_angle_to(b), abs=1e-9)


def test_look_at_optical_frame():
    # ENU world, camera at the origin looking north (+y) with up = +z: image x is east, y is down
    p = look_at([0, 0, 0], [0, 5, 0], up=[0, 0, 1])
    np.testing.assert_allclose(p.R, np.column_stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]]), atol=1e-12)
    target = np.array([0.3, -0.2, 2.0])
    cam = look_at([1.0, 2.0, -1.0], target, up=[0, -1, 0])
    in_cam = cam.inverse().apply(target)
    np.testing.assert_allclose(in_cam[:2], 0, atol=1e-12)
    assert in_cam[2] > 0
    with pytest.raises(GeometryError):
        look_at([0, 0, 0], [0, 0, 1], up=[0, 0, 1])


@pytest.mark.parametrize("R, t", [(np.eye(3) * 2, [0, 0, 0]), (np.diag([1.0, 1, -1]), [0, 0, 0]),
                                  (np.eye(3), [0, np.nan, 0]), (np.eye(2), [0, 0, 0])])
def test_bad_pose_raises(R, t):
    with pytest.raises(GeometryError):
        Pose(R, t)


def test_zero_quaternion_raises():
    with pytest.raises(GeometryError):
        Pose.from_quaternion([0, 0, 0, 0])


def test_target_object_points_order_and_extents():
    b = ChessboardTarget(4, 3, 0.05, 0.02)
    assert b.pattern_size == (4, 3) and b.n_corners == 12
    pts = b.object_points
    assert pts.shape == (12, 3) and pts.dtype == np.float64
    np.testing.assert_allclose(pts[:5], [[0, 0, 0], [0.05, 0, 0], [0.10, 0, 0], [0.15, 0, 0], [0, 0.05, 0]])
    np.testing.assert_allclose(b.squares_extent_m, (-0.05, 0.20, -0.05, 0.15))
    np.testing.assert_allclose(b.extent_m, (-0.07, 0.22, -0.07, 0.17))
    np.testing.assert_allclose(b.size_m, (0.29, 0.24))
    np.testing.assert_allclose(b.center, [0.075, 0.05, 0])
    assert ChessboardTarget(4, 3, 0.05).border_m == 0.05  # default border: one square


def test_target_reflectance_pattern():
    b = ChessboardTarget(4, 3, 0.05, 0.02)
    sq = 0.05
    # cell (-1, -1) (touching the first inner corner from outside) is black, neighbours white
    assert b.reflectance(-0.5 * sq, -0.5 * sq) == 0.0
    assert b.reflectance(0.5 * sq, -0.5 * sq) == 1.0
    assert b.reflectance(0.5 * sq, 0.5 * sq) == 0.0
    assert b.reflectance(-sq - 0.01, 0.0) == 1.0  # white border
    assert np.isnan(b.reflectance(-sq - 0.03, 0.0))  # off the board
    # checker: 5 x 4 squares, alternating
    cx = (np.arange(-1, 4) + 0.5) * sq
    cy = (np.arange(-1, 3) + 0.5) * sq
    r = b.reflectance(cx[None, :], cy[:, None])
    np.testing.assert_array_equal(r, (np.add.outer(np.arange(4), np.arange(5)) % 2).astype(float))


@pytest.mark.parametrize("kw", [dict(inner_cols=1, inner_rows=3, square_size_m=0.1),
                                dict(inner_cols=3.5, inner_rows=3, square_size_m=0.1),
                                dict(inner_cols=3, inner_rows=3, square_size_m=0.0),
                                dict(inner_cols=3, inner_rows=3, square_size_m="a"),
                                dict(inner_cols=3, inner_rows=3, square_size_m=0.1, border_m=-0.01),
                                dict(inner_cols=True, inner_rows=3, square_size_m=0.1)])
def test_bad_target_raises(kw):
    with pytest.raises(TargetError):
        ChessboardTarget(**kw)
