"""rpa_common.rotations against independent references: OpenCV's Rodrigues, pymavlink's
(ArduPilot-derived) quaternion/DCM/Euler code, a real MAVLink encode/decode, hand-derived
matrices, MAVROS's ftf constants; plus property tests over seeded random rotations."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.quaternion import QuaternionBase
from rpa_common.errors import GeometryError

from rpa_common import rotations as rot

N = 400
DEG = math.pi / 180.0


def Rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rodrigues(w) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def random_rvecs(n: int, seed: int) -> np.ndarray:
    """Rotation vectors with uniform directions and angles in (0, pi)."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(1e-3, math.pi - 1e-3, size=(n, 1))


def random_quats(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_euler(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-math.pi, math.pi, n), rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, n),
                            rng.uniform(-math.pi, math.pi, n)])


def same_angle(a: float, b: float) -> float:
    return abs(rot.wrap_pi(a - b))


# ---------------------------------------------------------------- quaternions
def test_quaternion_matrix_agrees_with_opencv_for_random_rotations():
    """q of axis n, angle t is (n sin(t/2), cos(t/2)); its matrix is OpenCV's Rodrigues."""
    for w in random_rvecs(N, seed=1):
        t = float(np.linalg.norm(w))
        q = np.append(w / t * math.sin(t / 2), math.cos(t / 2))
        np.testing.assert_allclose(rot.matrix_from_quaternion(q), rodrigues(w), atol=1e-12)
        np.testing.assert_allclose(rot.quaternion_from_matrix(rodrigues(w)), q, atol=1e-12)  # w >= 0 here


def test_quaternion_matrix_agrees_with_pymavlink_in_wxyz_order():
    for q in random_quats(N, seed=2):
        q_wxyz = rot.quat_wxyz_from_xyzw(q)
        np.testing.assert_allclose(rot.matrix_from_quaternion(q), QuaternionBase(list(q_wxyz)).dcm, atol=1e-12)


def test_quaternion_round_trips_in_both_orders_and_q_minus_q_is_one_rotation():
    for q in random_quats(N, seed=3):
        R = rot.matrix_from_quaternion(q)
        np.testing.assert_allclose(R, rot.matrix_from_quaternion(-q), atol=1e-15)
        back = rot.quaternion_from_matrix(R)
        assert back[3] >= 0.0
        assert abs(float(back @ q)) == pytest.approx(1.0, abs=1e-12)
        wxyz = rot.quat_wxyz_from_xyzw(back)
        assert wxyz.tolist() == [back[3], back[0], back[1], back[2]]
        np.testing.assert_array_equal(rot.quat_xyzw_from_wxyz(wxyz), back)
        np.testing.assert_allclose(rot.matrix_from_quaternion(rot.quat_xyzw_from_wxyz(wxyz)), R, atol=1e-12)


def test_quaternion_product_is_the_matrix_product_and_conjugate_the_inverse():
    qs = random_quats(2 * N, seed=4)
    for a, b in zip(qs[:N], qs[N:], strict=True):
        np.testing.assert_allclose(rot.matrix_from_quaternion(rot.quaternion_multiply(a, b)),
                                   rot.matrix_from_quaternion(a) @ rot.matrix_from_quaternion(b), atol=1e-12)
        np.testing.assert_allclose(rot.quaternion_multiply(a, rot.quaternion_conjugate(a)), [0, 0, 0, 1], atol=1e-12)


def test_quaternion_of_the_half_turns_by_hand():
    for R, axis in [(np.diag([1.0, -1.0, -1.0]), 0), (np.diag([-1.0, 1.0, -1.0]), 1), (np.diag([-1.0, -1.0, 1.0]), 2)]:
        expect = np.zeros(4)
        expect[axis] = 1.0
        np.testing.assert_allclose(np.abs(rot.quaternion_from_matrix(R)), expect, atol=1e-15)


@pytest.mark.parametrize("bad", [(0, 0, 0, 0), (math.nan, 0, 0, 1), (0, math.inf, 0, 1), (0, 0, 1)])
def test_a_bad_quaternion_is_a_clear_value_error(bad):
    with pytest.raises(GeometryError, match="quaternion"):
        rot.matrix_from_quaternion(bad)
    assert issubclass(GeometryError, ValueError)


# ---------------------------------------------------------------- Euler angles
def test_euler_zyx_is_intrinsic_yaw_then_pitch_then_roll():
    """MAVLink's Euler angles: yaw about z, then pitch about the NEW y, then roll about the newest x
    (each turn about the current body axis, built with OpenCV's Rodrigues)."""
    for roll, pitch, yaw in random_euler(N, seed=5):
        R1 = rodrigues([0.0, 0.0, yaw])
        R2 = rodrigues(pitch * R1[:, 1]) @ R1
        R3 = rodrigues(roll * R2[:, 0]) @ R2
        M = rot.matrix_from_euler_zyx(roll, pitch, yaw)
        np.testing.assert_allclose(M, R3, atol=1e-12)
        np.testing.assert_allclose(M, Rz(yaw) @ Ry(pitch) @ Rx(roll), atol=1e-12)  # = fixed axes x, y, z


def test_euler_agrees_with_pymavlink_both_ways():
    for rpy in random_euler(N, seed=6):
        ref = QuaternionBase(list(rpy))  # pymavlink: [roll, pitch, yaw] -> w, x, y, z
        np.testing.assert_allclose(rot.matrix_from_euler_zyx(*rpy), ref.dcm, atol=1e-12)
        q_wxyz = rot.quat_wxyz_from_xyzw(rot.quaternion_from_matrix(rot.matrix_from_euler_zyx(*rpy)))
        assert abs(float(q_wxyz @ ref.q)) == pytest.approx(1.0, abs=1e-12)
        got = rot.euler_zyx_from_matrix(QuaternionBase(list(ref.q)).dcm)
        for a, b in zip(got, QuaternionBase(list(ref.q)).euler, strict=True):
            assert same_angle(a, b) < 1e-9


def test_euler_round_trips_through_matrix_and_quaternion():
    for roll, pitch, yaw in random_euler(N, seed=7):
        R = rot.matrix_from_euler_zyx(roll, pitch, yaw)
        got = rot.euler_zyx_from_matrix(rot.matrix_from_quaternion(rot.quaternion_from_matrix(R)))
        assert [same_angle(a, b) for a, b in zip(got, (roll, pitch, yaw), strict=True)] == pytest.approx([0, 0, 0],
                                                                                                       abs=1e-9)
    for q in random_quats(N, seed=8):
        R = rot.matrix_from_quaternion(q)
        roll, pitch, yaw = rot.euler_zyx_from_matrix(R)
        assert -math.pi / 2 <= pitch <= math.pi / 2
        np.testing.assert_allclose(rot.matrix_from_euler_zyx(roll, pitch, yaw), R, atol=1e-12)


@pytest.mark.parametrize("pitch_deg", [90.0, -90.0])
def test_gimbal_lock_gives_a_valid_decomposition_that_reproduces_the_matrix(pitch_deg):
    rng = np.random.default_rng(9)
    for roll, yaw in rng.uniform(-math.pi, math.pi, size=(N, 2)):
        for pitch in (pitch_deg * DEG, pitch_deg * DEG * (1 - 1e-9)):  # at the lock and just short of it
            R = rot.matrix_from_euler_zyx(roll, pitch, yaw)
            angles = rot.euler_zyx_from_matrix(R)
            assert all(math.isfinite(a) for a in angles)
            np.testing.assert_allclose(rot.matrix_from_euler_zyx(*angles), R, atol=1e-7)
        r, p, y = rot.euler_zyx_from_matrix(rot.matrix_from_euler_zyx(roll, pitch_deg * DEG, yaw))
        assert r == 0.0 and p == pytest.approx(pitch_deg * DEG)
        # only yaw - roll (pitch +90) or yaw + roll (pitch -90) is defined; it all goes to yaw
        assert same_angle(y, yaw - roll if pitch_deg > 0 else yaw + roll) < 1e-9


# ---------------------------------------------------------------- so(3)
def test_so3_exp_and_log_agree_with_opencv():
    for w in random_rvecs(N, seed=10):
        np.testing.assert_allclose(rot.so3_exp(w), rodrigues(w), atol=1e-12)
        np.testing.assert_allclose(rot.so3_log(rodrigues(w)), cv2.Rodrigues(rodrigues(w))[0].ravel(), atol=1e-9)
        np.testing.assert_allclose(rot.so3_log(rot.so3_exp(w)), w, atol=1e-9)


def test_so3_round_trips_at_tiny_angles_and_near_the_half_turn():
    rng = np.random.default_rng(11)
    for _ in range(N):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        for angle in (1e-12, 1e-8, 1e-6, 1e-3, math.pi - 0.3, math.pi - 1e-4, math.pi - 1e-9):
            w = axis * angle
            back = rot.so3_log(rot.so3_exp(w))
            np.testing.assert_allclose(back, w, rtol=1e-6, atol=1e-15)
            R = rot.so3_exp(w)
            np.testing.assert_allclose(R, rodrigues(w), atol=1e-12)
            assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14  # orthonormal to double precision
    # exactly a half turn: the axis is defined up to its sign, and exp(log(R)) is R
    for R in (np.diag([1.0, -1.0, -1.0]), rodrigues([0.0, math.pi / math.sqrt(2), math.pi / math.sqrt(2)])):
        w = rot.so3_log(R)
        assert np.linalg.norm(w) == pytest.approx(math.pi)
        np.testing.assert_allclose(rot.so3_exp(w), R, atol=1e-12)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(12)
    for v, u in rng.normal(size=(N, 2, 3)):
        np.testing.assert_allclose(rot.skew(v) @ u, np.cross(v, u), atol=1e-12)


# ---------------------------------------------------------------- angles between rotations
def test_angle_is_symmetric_equal_to_the_log_norm_and_to_the_quaternion_angle():
    Ra = [rodrigues(w) for w in random_rvecs(N, seed=13)]
    Rb = [rodrigues(w) for w in random_rvecs(N, seed=14)]
    qa = np.array([rot.quaternion_from_matrix(R) for R in Ra])
    qb = np.array([rot.quaternion_from_matrix(R) for R in Rb])
    q_angles = rot.quaternion_angle(qa, -qb)  # -q: the same rotations
    for a, b, qang in zip(Ra, Rb, q_angles, strict=True):
        ang = rot.rotation_angle(a, b)
        assert ang == pytest.approx(rot.rotation_angle(b, a), abs=1e-12)
        assert ang == pytest.approx(float(np.linalg.norm(rot.so3_log(a.T @ b))), abs=1e-12)
        assert ang == pytest.approx(float(np.linalg.norm(cv2.Rodrigues(a.T @ b)[0])), abs=1e-9)
        assert qang == pytest.approx(ang, abs=1e-9)
        assert 0.0 <= ang <= math.pi


def test_quaternion_angle_by_hand_tiny_and_sign_free():
    q = np.array([[0, 0, 0, 1.0]])
    half = math.radians(10) / 2
    r = np.array([[0, 0, math.sin(half), math.cos(half)]])
    assert math.isclose(np.degrees(rot.quaternion_angle(q, r))[0], 10.0, rel_tol=1e-9)
    assert math.isclose(rot.quaternion_angle(r, -r)[0], 0.0, abs_tol=1e-12)  # q and -q are one rotation
    tiny = np.array([math.sin(5e-10), 0, 0, math.cos(5e-10)])  # 1e-9 rad about x
    assert rot.quaternion_angle(np.array([0, 0, 0, 1.0]), tiny) == pytest.approx(1e-9, rel=1e-6)
    assert rot.rotation_angle(np.eye(3), Rx(1e-9)) == pytest.approx(1e-9, rel=1e-6)


def test_slerp_moves_along_the_geodesic_at_constant_rate():
    qs = random_quats(2 * N, seed=15)
    for a, b, s in zip(qs[:N], qs[N:], np.random.default_rng(16).uniform(0, 1, N), strict=True):
        total = rot.quaternion_angle(a, b)
        mid = rot.slerp(a, b, s)
        assert rot.quaternion_angle(a, mid) == pytest.approx(s * total, abs=1e-7)
        assert rot.quaternion_angle(mid, b) == pytest.approx((1 - s) * total, abs=1e-7)


# ---------------------------------------------------------------- ENU/FLU <-> NED/FRD
def test_rep103_enu_to_ned_and_flu_to_frd_maps():
    v = np.array([1.0, 2.0, 3.0])
    assert rot.enu_to_ned(v).tolist() == [2.0, 1.0, -3.0]   # (x, y, z) -> (y, x, -z)
    assert rot.ned_to_enu([2.0, 1.0, -3.0]).tolist() == v.tolist()
    assert (rot.R_NED_ENU @ v).tolist() == [2.0, 1.0, -3.0]
    assert rot.flu_to_frd(v).tolist() == [1.0, -2.0, -3.0]  # (x, y, z) -> (x, -y, -z)
    assert rot.frd_to_flu([1.0, -2.0, -3.0]).tolist() == v.tolist()
    assert (rot.R_FLU_FRD @ v).tolist() == [1.0, -2.0, -3.0]
    for M in (rot.R_NED_ENU, rot.R_FLU_FRD):  # proper rotations, their own inverses
        assert np.linalg.det(M) == pytest.approx(1.0)
        np.testing.assert_array_equal(M @ M, np.eye(3))


def test_orientation_change_matches_mavros_ftf_quaternions():
    """MAVROS frame_tf: q_ned_frd = NED_ENU_Q * q_enu_flu * AIRCRAFT_BASELINK_Q with
    NED_ENU_Q = quaternion_from_rpy(pi, 0, pi/2) and AIRCRAFT_BASELINK_Q = quaternion_from_rpy(pi, 0, 0)."""
    ned_enu_q = rot.quaternion_from_matrix(rot.matrix_from_euler_zyx(math.pi, 0.0, math.pi / 2))
    aircraft_baselink_q = rot.quaternion_from_matrix(rot.matrix_from_euler_zyx(math.pi, 0.0, 0.0))
    np.testing.assert_allclose(rot.matrix_from_quaternion(ned_enu_q), rot.R_NED_ENU, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_quaternion(aircraft_baselink_q), rot.R_FLU_FRD, atol=1e-15)
    for q in random_quats(N, seed=17):
        ftf = rot.quaternion_multiply(rot.quaternion_multiply(ned_enu_q, q), aircraft_baselink_q)
        R_ned_frd = rot.orientation_enu_to_ned(rot.matrix_from_quaternion(q))
        np.testing.assert_allclose(rot.matrix_from_quaternion(ftf), R_ned_frd, atol=1e-12)
        np.testing.assert_allclose(rot.orientation_ned_to_enu(R_ned_frd), rot.matrix_from_quaternion(q), atol=1e-12)
        got = rot.attitude_enu_to_ned(q)
        for a, b in zip(got, rot.euler_zyx_from_matrix(R_ned_frd), strict=True):
            assert same_angle(a, b) < 1e-9
        assert abs(float(rot.attitude_ned_to_enu(*got) @ q)) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(("enu_yaw_deg", "ned_yaw_deg"), [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (30.0, 60.0)])
def test_facing_east_is_enu_yaw_0_and_ned_yaw_plus_90(enu_yaw_deg, ned_yaw_deg):
    half = enu_yaw_deg * DEG / 2
    roll, pitch, yaw = rot.attitude_enu_to_ned((0.0, 0.0, math.sin(half), math.cos(half)))
    assert roll == pytest.approx(0.0, abs=1e-12) and pitch == pytest.approx(0.0, abs=1e-12)
    assert same_angle(yaw, ned_yaw_deg * DEG) < 1e-12


def test_attitude_at_gimbal_lock_takes_the_matrix_path():
    R_ned_frd = rot.matrix_from_euler_zyx(0.4, math.pi / 2, -1.1)  # nose straight up
    q = rot.quaternion_from_matrix(rot.orientation_ned_to_enu(R_ned_frd))
    angles = rot.attitude_enu_to_ned(q)
    assert angles[0] == 0.0
    np.testing.assert_allclose(rot.matrix_from_euler_zyx(*angles), R_ned_frd, atol=1e-7)
    with pytest.raises(ValueError):
        rot.attitude_enu_to_ned((0.0, 0.0, 0.0, 0.0))


def _via_mavlink(q_wxyz: np.ndarray) -> np.ndarray:
    """Encode ATTITUDE_QUATERNION with pymavlink and decode it again: what a peer reads."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = mav.attitude_quaternion_encode(1000, *(float(c) for c in q_wxyz), 0.0, 0.0, 0.0).pack(mav)
    m = mavlink2.MAVLink(None).decode(bytearray(buf))
    return np.array([m.q1, m.q2, m.q3, m.q4], dtype=np.float64)


def test_mavlink_attitude_quaternion_is_wxyz_with_yaw_clockwise_from_above():
    """Heading east (NED yaw +90 deg): seen from above (looking down +z_ned), the nose turned
    clockwise from north to east. MAVLink carries that as q1..q4 = w, x, y, z = (c45, 0, 0, s45)."""
    R_ned_frd = rot.matrix_from_euler_zyx(0.0, 0.0, 90 * DEG)
    np.testing.assert_allclose(R_ned_frd @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # nose (FRD x) -> east
    q_wxyz = rot.quat_wxyz_from_xyzw(rot.quaternion_from_matrix(R_ned_frd))
    np.testing.assert_allclose(q_wxyz, [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], atol=1e-15)
    for rpy in random_euler(50, seed=18):
        q_wxyz = rot.quat_wxyz_from_xyzw(rot.quaternion_from_matrix(rot.matrix_from_euler_zyx(*rpy)))
        peer = QuaternionBase(list(_via_mavlink(q_wxyz)))  # float32 on the wire
        for a, b in zip(peer.euler, rpy, strict=True):
            assert same_angle(a, b) < 1e-5


def test_vectorised_exp_and_log_agree_with_opencv_rodrigues_and_the_scalar_ones():
    rng = np.random.default_rng(21)
    axes = rng.normal(size=(60, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    near_half_turn = [2.9, 3.0, 3.1, 3.14, math.pi - 1e-9, math.pi - 1e-6, math.pi - 1e-4]
    angles = np.concatenate([[0.0, 1e-9, 1e-7], rng.uniform(0, math.pi - 1e-3, 50), near_half_turn])
    W = axes * angles[:, None]
    Rs = rot.so3_exp_many(W)
    for w, R in zip(W, Rs, strict=True):
        np.testing.assert_allclose(R, cv2.Rodrigues(w.reshape(3, 1))[0], atol=1e-12)
        np.testing.assert_allclose(R, rot.so3_exp(w), atol=1e-15)
    back = rot.so3_log_many(Rs)
    for b, R in zip(back, Rs, strict=True):
        np.testing.assert_allclose(b, rot.so3_log(R), atol=1e-12)
        np.testing.assert_allclose(rot.so3_exp(b), R, atol=1e-12)
    np.testing.assert_allclose(back[:53], W[:53], atol=1e-9)  # away from the half turn: the same vector
