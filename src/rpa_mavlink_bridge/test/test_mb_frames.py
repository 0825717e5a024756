"""ENU/FLU -> NED/FRD conversions against hand-worked cases and independent geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_common import rotations
from rpa_mavlink_bridge import frames

DEG = math.pi / 180.0


def quat_about(axis: str, angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation about one ROS body axis, written out by hand."""
    s, c = math.sin(angle_rad / 2), math.cos(angle_rad / 2)
    return {"x": (s, 0.0, 0.0, c), "y": (0.0, s, 0.0, c), "z": (0.0, 0.0, s, c)}[axis]


def test_enu_position_1_2_3_is_ned_2_1_minus_3():
    assert rotations.enu_to_ned((1.0, 2.0, 3.0)).tolist() == [2.0, 1.0, -3.0]
    assert rotations.ned_to_enu((2.0, 1.0, -3.0)).tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize(("enu_yaw_deg", "ned_yaw_deg"), [
    (0.0, 90.0),     # nose east
    (90.0, 0.0),     # nose north
    (180.0, -90.0),  # nose west
    (-90.0, 180.0),  # nose south
    (30.0, 60.0),    # north-east-ish: heading 060
])
def test_level_heading_enu_yaw_to_ned_yaw(enu_yaw_deg: float, ned_yaw_deg: float):
    roll, pitch, yaw = rotations.attitude_enu_to_ned(quat_about("z", enu_yaw_deg * DEG))
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(0.0, abs=1e-12)
    assert rotations.wrap_pi(yaw - ned_yaw_deg * DEG) == pytest.approx(0.0, abs=1e-12)


def test_pitch_nose_up_is_negative_in_flu_and_positive_in_frd():
    # +10 deg about FLU y (left) turns the nose down: the FRD pitch is -10 deg.
    roll, pitch, _yaw = rotations.attitude_enu_to_ned(quat_about("y", 10 * DEG))
    assert pitch == pytest.approx(-10 * DEG)
    assert roll == pytest.approx(0.0, abs=1e-12)


def test_roll_right_wing_down_is_positive_in_both():
    # +10 deg about FLU x lifts the left (y) wing: right wing down, FRD roll +10 deg.
    roll, pitch, _yaw = rotations.attitude_enu_to_ned(quat_about("x", 10 * DEG))
    assert roll == pytest.approx(10 * DEG)
    assert pitch == pytest.approx(0.0, abs=1e-12)


def random_quats(n: int, seed: int = 1) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_euler_angles_describe_the_same_nose_and_belly_vectors():
    """Independent geometry: the body axes, carried to NED by swapping/negating components."""
    for q in random_quats(200):
        r_enu_flu = rotations.matrix_from_quaternion(q)
        nose_ned = rotations.enu_to_ned(r_enu_flu[:, 0])       # FLU +x = FRD +x
        right_ned = rotations.enu_to_ned(-r_enu_flu[:, 1])     # FRD +y = FLU -y
        belly_ned = rotations.enu_to_ned(-r_enu_flu[:, 2])     # FRD +z = FLU -z
        roll, pitch, yaw = rotations.attitude_enu_to_ned(q)
        r = rotations.matrix_from_euler_zyx(roll, pitch, yaw)
        np.testing.assert_allclose(r[:, 0], nose_ned, atol=1e-9)
        np.testing.assert_allclose(r[:, 1], right_ned, atol=1e-9)
        np.testing.assert_allclose(r[:, 2], belly_ned, atol=1e-9)
        # heading = compass bearing of the nose; pitch = nose elevation
        assert rotations.wrap_pi(yaw - math.atan2(nose_ned[1], nose_ned[0])) == pytest.approx(0.0, abs=1e-7)
        assert pitch == pytest.approx(math.asin(-nose_ned[2]), abs=1e-9)


def test_round_trip_ned_to_enu_returns_the_same_rotation():
    for q in random_quats(100, seed=2):
        q2 = rotations.attitude_ned_to_enu(*rotations.attitude_enu_to_ned(q))
        assert abs(float(np.dot(q, q2))) == pytest.approx(1.0, abs=1e-9)  # q and -q are the same rotation


def test_quaternion_to_matrix_of_90_deg_yaw_by_hand():
    np.testing.assert_allclose(rotations.matrix_from_quaternion(quat_about("z", 90 * DEG)),
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    with pytest.raises(ValueError):
        rotations.matrix_from_quaternion((0, 0, 0, 0))
    with pytest.raises(ValueError):
        rotations.matrix_from_quaternion((math.nan, 0, 0, 1))


def test_upper_triangle_layout_is_row_major():
    m = np.arange(36, dtype=float).reshape(6, 6)
    m = m + m.T  # symmetric, all entries distinct above the diagonal
    packed = frames.pack_upper_triangle(m)
    assert len(packed) == 21
    assert packed[:6] == [m[0, j] for j in range(6)]     # first row
    assert packed[6:11] == [m[1, j] for j in range(1, 6)]  # second row from the diagonal
    assert [packed[i] for i in (0, 6, 11, 15, 18, 20)] == [m[i, i] for i in range(6)]
    np.testing.assert_array_equal(frames.unpack_upper_triangle(packed), m)


def diag_cov(*d: float) -> np.ndarray:
    return np.diag(d)


def test_covariance_nose_east_swaps_x_y_and_keeps_axes_roll_pitch_yaw():
    # nose east: rotation about east = roll, about north = (minus) pitch, about up = (minus) yaw
    cov = diag_cov(1.0, 4.0, 9.0, 0.01, 0.02, 0.03)
    out = frames.pose_covariance_enu_to_ned(cov, rotations.attitude_enu_to_ned((0, 0, 0, 1)))
    np.testing.assert_allclose(out, diag_cov(4.0, 1.0, 9.0, 0.01, 0.02, 0.03), atol=1e-12)


def test_covariance_nose_north_exchanges_roll_and_pitch():
    # nose north: rotation about east is pitch, about north is roll
    cov = diag_cov(1.0, 4.0, 9.0, 0.01, 0.02, 0.03)
    out = frames.pose_covariance_enu_to_ned(cov, rotations.attitude_enu_to_ned(quat_about("z", 90 * DEG)))
    np.testing.assert_allclose(out, diag_cov(4.0, 1.0, 9.0, 0.02, 0.01, 0.03), atol=1e-12)


def test_covariance_cross_terms_follow_the_axes():
    cov = diag_cov(1.0, 1.0, 1.0, 0.01, 0.01, 0.01)
    cov[0, 1] = cov[1, 0] = 0.3  # east-north
    cov[0, 2] = cov[2, 0] = 0.5  # east-up -> east-down: sign flips
    cov[1, 5] = cov[5, 1] = 0.002  # north with rotation about up -> north with yaw (about down): sign flips
    out = frames.pack_upper_triangle(
        frames.pose_covariance_enu_to_ned(cov, rotations.attitude_enu_to_ned((0, 0, 0, 1))))
    assert out[1] == pytest.approx(0.3)      # (N, E)
    assert out[7] == pytest.approx(-0.5)     # (E, D): row 1, column 2
    assert out[5] == pytest.approx(-0.002)   # (N, yaw): row 0, column 5
    assert out[2] == pytest.approx(0.0)      # (N, D) stays 0


def _batch_rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w, axis=1)[:, None, None]
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k = k - np.transpose(k, (0, 2, 1))
    th = np.maximum(theta, 1e-15)
    return np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th ** 2 * (k @ k)


def test_covariance_matches_monte_carlo_of_perturbed_poses():
    """Sample ROS pose errors (world-axis small rotations), convert each pose, compare covariances."""
    rng = np.random.default_rng(7)
    q = rotations.attitude_ned_to_enu(0.3, -0.4, 2.0)  # a tilted, turned attitude
    a = np.array([0.3, 0.3, 0.3, 0.01, 0.01, 0.01])[:, None] * rng.normal(size=(6, 6))  # scaled rows
    cov = a @ a.T + np.diag([0.01, 0.01, 0.01, 1e-5, 1e-5, 1e-5])
    n = 100_000
    d = rng.multivariate_normal(np.zeros(6), cov, size=n)
    r0 = rotations.matrix_from_quaternion(q)
    r = _batch_rotvec_to_matrix(d[:, 3:]) @ r0                            # perturbation about world axes
    r_ned = rotations.R_NED_ENU @ r @ rotations.R_FLU_FRD
    rpy = np.stack([np.arctan2(r_ned[:, 2, 1], r_ned[:, 2, 2]), np.arcsin(-r_ned[:, 2, 0]),
                    np.arctan2(r_ned[:, 1, 0], r_ned[:, 0, 0])], axis=1)
    rpy0 = np.array(rotations.attitude_enu_to_ned(q))
    drpy = (rpy - rpy0 + np.pi) % (2 * np.pi) - np.pi
    dpos = d[:, [1, 0, 2]] * np.array([1, 1, -1])
    empirical = np.cov(np.hstack([dpos, drpy]).T)
    analytic = frames.pose_covariance_enu_to_ned(cov, tuple(rpy0))
    scale = np.sqrt(np.outer(np.diag(analytic), np.diag(analytic)))
    np.testing.assert_allclose(empirical / scale, analytic / scale, atol=0.03)


def test_position_covariance_rotation():
    c = np.array([[1.0, 0.2, 0.3], [0.2, 2.0, 0.4], [0.3, 0.4, 3.0]])
    out = frames.position_covariance_enu_to_ned(c)
    np.testing.assert_allclose(out, [[2.0, 0.2, -0.4], [0.2, 1.0, -0.3], [-0.4, -0.3, 3.0]])


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.3, -0.4, 2.0), (-1.0, 1.2, -2.5), (0.1, 1.5703, 0.3)])
def test_closed_form_euler_rate_inverse(rpy):
    np.testing.assert_allclose(frames.euler_rate_matrix_inverse(*rpy) @ frames.euler_rate_matrix(*rpy),
                               np.eye(3), atol=1e-9)


def test_scalar_attitude_matches_the_matrix_path():
    for q in random_quats(300, seed=5):
        r_ned_frd = rotations.orientation_enu_to_ned(rotations.matrix_from_quaternion(q))
        expect = rotations.euler_zyx_from_matrix(r_ned_frd)
        got = rotations.attitude_enu_to_ned(q * 3.0)  # an unnormalised quaternion is the same rotation
        wrapped = [rotations.wrap_pi(a - b) for a, b in zip(got, expect, strict=True)]
        assert wrapped == pytest.approx([0, 0, 0], abs=1e-9)
