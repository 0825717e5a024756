"""The one home of rotation math in the suite (numpy only, no ROS): quaternions, matrices,
Euler angles, so(3), and the ROS ENU/FLU <-> MAVLink NED/FRD change of axes.

Conventions
-----------
Rotation matrix: ``R_b_in_a`` (or ``R_ab``) maps vectors of frame ``b`` into frame ``a``,
``v_a = R @ v_b``; composition is the matrix product.

Quaternions, Hamilton (``i j k = -1``), the same rotation as the matrix. Two orders exist
and both are spelt out in every name that takes one:

- ``xyzw``: ROS (``geometry_msgs/Quaternion``), tf2, Eigen's coefficients. The functions
  here take and return this order.
- ``wxyz``: MAVLink (``ATTITUDE_QUATERNION.q1..q4``, ``ATT_POS_MOCAP.q``) and ArduPilot's
  ``Quaternion`` (``q1`` = w). Convert at the boundary with :func:`quat_wxyz_from_xyzw` and
  :func:`quat_xyzw_from_wxyz`.

Returned quaternions are normalised with ``w >= 0``; ``q`` and ``-q`` are one rotation.

Euler angles are MAVLink's / ArduPilot's (and REP-103's fixed-axis roll, pitch, yaw, which is
the same matrix): ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, i.e. intrinsic Z-Y'-X'' (yaw first,
then pitch about the new y, then roll about the newest x). In NED/FRD, yaw is the heading,
positive clockwise seen from above (north 0, east +90 deg), pitch is positive nose up and roll
positive right wing down. At gimbal lock (pitch = +-90 deg) only ``yaw - roll`` (or
``yaw + roll``) is defined: :func:`euler_zyx_from_matrix` puts all of it in yaw with roll 0.

so(3): :func:`so3_exp` of a rotation vector (axis times angle, OpenCV's ``rvec``) and its
inverse :func:`so3_log`, accurate at tiny angles and at the half turn.

Frames (REP-103 for ROS, MAVROS's ``frame_tf`` for the change):

- ROS world ENU (x east, y north, z up), body FLU (x forward, y left, z up);
- MAVLink local NED (x north, y east, z down), body FRD (x forward, y right, z down).

Both changes of axes are proper rotations and their own inverses:
``R_NED_ENU`` maps ENU ``(e, n, u)`` -> NED ``(n, e, -u)``; ``R_FLU_FRD`` maps FRD
``(f, r, d)`` -> FLU ``(f, -r, -d)``. An orientation changes as
``R_ned_frd = R_NED_ENU @ R_enu_flu @ R_FLU_FRD``. Worked example: level, nose east is ENU
yaw 0 and NED yaw +90 deg; nose north is ENU yaw +90 deg and NED yaw 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rpa_common.errors import GeometryError

ArrayLike = np.ndarray | Sequence[float]

R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Maps world vectors ENU -> NED (and, being its own inverse, NED -> ENU)."""

R_FLU_FRD = np.diag([1.0, -1.0, -1.0])
"""Maps body vectors FRD -> FLU (its own inverse: FLU -> FRD)."""

CAMERA_DOWN_RPY_DEG = (180.0, 0.0, -90.0)
"""Optical frame (REP-103: x right, y down, z forward) in base_link (FLU), roll-pitch-yaw in degrees,
for a camera looking straight down with the image top towards the vehicle's front."""
CAMERA_FORWARD_RPY_DEG = (-90.0, 0.0, -90.0)
"""Optical frame in base_link for a camera looking forward along base_link x, image up = vehicle up."""

_GIMBAL_LOCK_COS = 1e-6
"""Below this cos(pitch), roll and yaw are not separable (about 0.00006 deg from +-90)."""


# ---------------------------------------------------------------- quaternions
def quat_wxyz_from_xyzw(q_xyzw: ArrayLike) -> np.ndarray:
    """ROS order ``(x, y, z, w)`` -> MAVLink/ArduPilot order ``(w, x, y, z)`` (no normalisation)."""
    x, y, z, w = _four(q_xyzw)
    return np.array([w, x, y, z])


def quat_xyzw_from_wxyz(q_wxyz: ArrayLike) -> np.ndarray:
    """MAVLink/ArduPilot order ``(w, x, y, z)`` -> ROS order ``(x, y, z, w)`` (no normalisation)."""
    w, x, y, z = _four(q_wxyz)
    return np.array([x, y, z, w])


def _four(q: ArrayLike) -> np.ndarray:
    a = np.asarray(q, dtype=np.float64).reshape(-1)
    if a.shape != (4,):
        raise GeometryError(f"a quaternion is 4 numbers, got {a.tolist()}")
    return a


def unit_quaternion(q_xyzw: ArrayLike) -> np.ndarray:
    """``q`` normalised; GeometryError (a ValueError) for a non-finite or (near) zero one."""
    q = _four(q_xyzw)
    if not np.all(np.isfinite(q)):
        raise GeometryError(f"a quaternion is 4 finite numbers (x, y, z, w), got {q.tolist()}")
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise GeometryError("a zero quaternion is not a rotation")
    return q / n


def _canonical(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion(q_xyzw: ArrayLike) -> np.ndarray:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (normalised first)."""
    x, y, z, w = unit_quaternion(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_from_matrix(R: ArrayLike) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)``, ``w >= 0``, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return _canonical(np.array(q))


def quaternion_multiply(a_xyzw: ArrayLike, b_xyzw: ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b`` (the rotation ``b`` first, then ``a``: ``R(a) @ R(b)``)."""
    ax, ay, az, aw = _four(a_xyzw)
    bx, by, bz, bw = _four(b_xyzw)
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quaternion_conjugate(q_xyzw: ArrayLike) -> np.ndarray:
    """``(-x, -y, -z, w)``: the inverse rotation of a unit quaternion."""
    x, y, z, w = _four(q_xyzw)
    return np.array([-x, -y, -z, w])


def quaternion_angle(q1: ArrayLike, q2: ArrayLike) -> np.ndarray | float:
    """Angle (rad, in [0, pi]) of the rotation between unit quaternions, row by row for (N, 4).

    Either component order, as long as both agree. ``q`` and ``-q`` are the same rotation.
    Written as ``4 atan2(|q1 - q2|, |q1 + q2|)`` (q2 on q1's side), accurate at tiny angles
    where ``2 acos(|q1 . q2|)`` is not.
    """
    a = np.asarray(q1, dtype=np.float64)
    b = np.asarray(q2, dtype=np.float64)
    single = a.ndim == 1 and b.ndim == 1
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    b = np.where(np.sum(a * b, axis=1, keepdims=True) < 0.0, -b, b)
    out = 4.0 * np.arctan2(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))
    return float(out[0]) if single else out


def slerp(q0_xyzw: ArrayLike, q1_xyzw: ArrayLike, s: float) -> np.ndarray:
    """Spherical linear interpolation (shortest arc) from ``q0`` (s=0) to ``q1`` (s=1)."""
    q0 = unit_quaternion(q0_xyzw)
    q1 = unit_quaternion(q1_xyzw)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        theta = math.acos(d)
        q = (math.sin((1.0 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)
    return _canonical(q)


# ---------------------------------------------------------------- Euler angles (Z-Y-X)
def matrix_from_euler_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def euler_zyx_from_matrix(R: ArrayLike) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` in radians with ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    Roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2]. At gimbal lock (pitch = +-90 deg) roll
    is set to 0 and the rotation goes to yaw; the angles still reproduce ``R``.
    """
    m = np.asarray(R, dtype=np.float64)
    return _euler_zyx(m[0, 0], m[1, 0], m[2, 0], m[2, 1], m[2, 2], m[0, 1], m[1, 1])


def _euler_zyx(m00: float, m10: float, m20: float, m21: float, m22: float,
               m01: float, m11: float) -> tuple[float, float, float]:
    pitch = math.asin(max(-1.0, min(1.0, -m20)))
    if math.cos(pitch) > _GIMBAL_LOCK_COS:
        return math.atan2(m21, m22), pitch, math.atan2(m10, m00)
    return 0.0, pitch, math.atan2(-m01, m11)


def wrap_pi(angle: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------- so(3)
def skew(v: ArrayLike) -> np.ndarray:
    """``[v]x``: the matrix with ``skew(v) @ u == cross(v, u)``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(w: ArrayLike) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (axis * angle, rad): Rodrigues' formula."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    theta2 = float(w @ w)
    K = skew(w)
    if theta2 < 1e-12:  # Taylor series, exact to double precision below 1e-6 rad
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R: ArrayLike) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix; accurate at tiny
    angles and near the half turn (where the antisymmetric part vanishes)."""
    R = np.asarray(R, dtype=np.float64)
    c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin(theta) * axis
    s = float(np.linalg.norm(v))
    if c > -0.9:
        return v if s < 1e-15 else v * (math.atan2(s, c) / s)
    # (R + R^T) / 2 = c I + (1 - c) n n^T: the axis from its largest column, the sign from v
    nn = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(nn)))
    n = nn[:, k] / math.sqrt(max(nn[k, k], 1e-300))
    n /= np.linalg.norm(n)
    if float(n @ v) < 0.0:
        n = -n
    return n * math.atan2(s, c)


def so3_exp_many(W: ArrayLike) -> np.ndarray:
    """:func:`so3_exp` of each row of ``W`` (N, 3): the (N, 3, 3) matrices, vectorised."""
    W = np.asarray(W, dtype=np.float64).reshape(-1, 3)
    theta2 = np.einsum("ni,ni->n", W, W)
    K = np.zeros((len(W), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -W[:, 2], W[:, 1], -W[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = W[:, 2], -W[:, 1], W[:, 0]
    small = theta2 < 1e-12
    theta = np.sqrt(np.where(small, 1.0, theta2))
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(theta) / theta)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(theta)) / np.where(small, 1.0, theta2))
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def so3_log_many(Rs: ArrayLike) -> np.ndarray:
    """:func:`so3_log` of each of the (N, 3, 3) matrices ``Rs``: the (N, 3) rotation vectors,
    vectorised (the few within ~25 deg of the half turn go through :func:`so3_log`)."""
    Rs = np.asarray(Rs, dtype=np.float64).reshape(-1, 3, 3)
    c = (np.trace(Rs, axis1=1, axis2=2) - 1.0) / 2.0
    v = 0.5 * np.stack([Rs[:, 2, 1] - Rs[:, 1, 2], Rs[:, 0, 2] - Rs[:, 2, 0], Rs[:, 1, 0] - Rs[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    scale = np.where(s < 1e-15, 1.0, np.arctan2(s, c) / np.where(s < 1e-15, 1.0, s))
    out = v * scale[:, None]
    for k in np.flatnonzero(c <= -0.9):
        out[k] = so3_log(Rs[k])
    return out


def rotation_angle(Ra: ArrayLike, Rb: ArrayLike) -> float:
    """Angle (rad, in [0, pi]) of the rotation between ``Ra`` and ``Rb``: ``|so3_log(Ra^T Rb)|``."""
    return float(np.linalg.norm(so3_log(np.asarray(Ra, dtype=np.float64).T @ np.asarray(Rb, dtype=np.float64))))


# ---------------------------------------------------------------- ENU/FLU <-> NED/FRD
def enu_to_ned(v: ArrayLike) -> np.ndarray:
    """A world vector (position, velocity) ENU -> NED: ``(e, n, u) -> (n, e, -u)``."""
    a = np.asarray(v, dtype=float)
    return np.array([a[1], a[0], -a[2]])


def ned_to_enu(v: ArrayLike) -> np.ndarray:
    """A world vector NED -> ENU: ``(n, e, d) -> (e, n, -d)``."""
    a = np.asarray(v, dtype=float)
    return np.array([a[1], a[0], -a[2]])


def flu_to_frd(v: ArrayLike) -> np.ndarray:
    """A body vector FLU -> FRD: ``(f, l, u) -> (f, -l, -u)`` (and FRD -> FLU, the same map)."""
    a = np.asarray(v, dtype=float)
    return np.array([a[0], -a[1], -a[2]])


frd_to_flu = flu_to_frd


def orientation_enu_to_ned(R_enu_flu: ArrayLike) -> np.ndarray:
    """``R_ned_frd`` (FRD body in NED) of ``R_enu_flu`` (FLU body in ENU, a ROS orientation)."""
    return R_NED_ENU @ np.asarray(R_enu_flu, dtype=np.float64) @ R_FLU_FRD


def orientation_ned_to_enu(R_ned_frd: ArrayLike) -> np.ndarray:
    """``R_enu_flu`` (FLU body in ENU) of ``R_ned_frd`` (FRD body in NED)."""
    return R_NED_ENU @ np.asarray(R_ned_frd, dtype=np.float64) @ R_FLU_FRD


def attitude_enu_to_ned(q_xyzw: ArrayLike) -> tuple[float, float, float]:
    """MAVLink ``(roll, pitch, yaw)`` (rad, FRD in NED) of a ROS orientation (FLU in ENU).

    The same as ``euler_zyx_from_matrix(orientation_enu_to_ned(matrix_from_quaternion(q)))``,
    written out in scalars because it runs for every pose (numpy's per-call overhead is 10x the
    work): ``R_ned_frd = R_NED_ENU @ R @ R_FLU_FRD`` takes R's rows in the order (1, 0, 2) with
    signs (+, +, -) and negates its columns 1 and 2. GeometryError for a zero or non-finite q.
    """
    x, y, z, w = (float(c) for c in q_xyzw)
    n2 = x * x + y * y + z * z + w * w
    if not math.isfinite(n2) or n2 < 1e-18:
        raise GeometryError(f"not a rotation quaternion: {tuple(q_xyzw)}")
    s = 2.0 / n2
    r00, r10, r20 = 1 - s * (y * y + z * z), s * (x * y + z * w), s * (x * z - y * w)
    r01, r11 = s * (x * y - z * w), 1 - s * (x * x + z * z)
    r21, r22 = s * (y * z + x * w), 1 - s * (x * x + y * y)
    # the elements of R_ned_frd that Z-Y-X Euler needs
    return _euler_zyx(r10, r00, -r20, r21, r22, -r11, -r01)


def attitude_ned_to_enu(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ROS quaternion ``(x, y, z, w)`` (FLU in ENU) of MAVLink Euler angles (FRD in NED)."""
    return quaternion_from_matrix(orientation_ned_to_enu(matrix_from_euler_zyx(roll, pitch, yaw)))
