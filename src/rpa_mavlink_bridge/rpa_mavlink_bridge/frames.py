"""The one home of ROS ENU/FLU <-> MAVLink NED/FRD conversions (numpy only, no ROS).

Conventions
-----------
ROS (REP-103): the world frame (``map``) is ENU (x east, y north, z up); the body
frame (``base_link``) is FLU (x forward, y left, z up). An orientation quaternion
``(x, y, z, w)`` rotates body vectors into world vectors (``v_enu = R_enu_flu v_flu``).

MAVLink / ArduPilot: the local frame is NED (x north, y east, z down); the body frame
is FRD (x forward, y right, z down). VISION_POSITION_ESTIMATE carries NED position
and Z-Y-X Euler angles (yaw about z-down, then pitch, then roll) of FRD in NED.

Both changes of axes are proper rotations (determinant +1):

- ``R_NED_ENU`` swaps x and y and negates z: ENU ``(e, n, u)`` -> NED ``(n, e, -u)``;
- ``R_FLU_FRD`` negates y and z: FRD ``(f, r, d)`` -> FLU ``(f, -r, -d)``.

So ``R_ned_frd = R_NED_ENU @ R_enu_flu @ R_FLU_FRD``. Worked example: a vehicle
level with its nose pointing east has ENU yaw 0 and NED yaw +90 deg; nose north is
ENU yaw +90 deg and NED yaw 0. Nose-up pitch is negative in FLU and positive in FRD;
right-wing-down roll is positive in both.

Covariance
----------
``geometry_msgs/PoseWithCovariance`` holds a row-major 6x6 matrix over
``(x, y, z, rotation about X, rotation about Y, rotation about Z)``, the rotations
being small rotations about the *fixed* (world) axes. MAVLink wants the covariance
of ``(x, y, z, roll, pitch, yaw)`` in NED, packed as the 21-element upper triangle
in row-major order. The position block is rotated by ``R_NED_ENU``; the rotation
block is rotated the same way (world-axis rotation vectors are axial vectors of a
proper rotation) and then mapped to Euler-angle increments through the inverse of
the Euler-rate matrix ``E`` (``omega_world = E @ d(roll, pitch, yaw)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Maps world vectors ENU -> NED (and, being its own inverse, NED -> ENU)."""

R_FLU_FRD = np.diag([1.0, -1.0, -1.0])
"""Maps body vectors FRD -> FLU (its own inverse: FLU -> FRD)."""

UPPER_TRIANGLE_6 = tuple((i, j) for i in range(6) for j in range(i, 6))
"""(row, column) of each of the 21 packed elements, row-major upper triangle."""

_GIMBAL_LOCK_COS = 1e-6


# ---------------------------------------------------------------- vectors
def enu_to_ned(v: Sequence[float]) -> np.ndarray:
    """A world vector (position, velocity) ENU -> NED: ``(e, n, u) -> (n, e, -u)``."""
    a = np.asarray(v, dtype=float)
    return np.array([a[1], a[0], -a[2]])


def ned_to_enu(v: Sequence[float]) -> np.ndarray:
    """A world vector NED -> ENU: ``(n, e, d) -> (e, n, -d)``."""
    a = np.asarray(v, dtype=float)
    return np.array([a[1], a[0], -a[2]])


# ---------------------------------------------------------------- rotations
def quat_to_matrix(q_xyzw: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion ``(x, y, z, w)``; normalises it first.

    Raises ``ValueError`` for a non-finite or (near) zero quaternion.
    """
    x, y, z, w = (float(c) for c in q_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"not a rotation quaternion: {tuple(q_xyzw)}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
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
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def euler_zyx_from_matrix(r: np.ndarray) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` in radians with ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    At gimbal lock (pitch = +-90 deg) roll is set to 0 and the rotation goes to yaw.
    """
    m = np.asarray(r, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if math.cos(pitch) > _GIMBAL_LOCK_COS:
        roll = math.atan2(m[2, 1], m[2, 2])
        yaw = math.atan2(m[1, 0], m[0, 0])
    else:
        roll = 0.0
        yaw = math.atan2(-m[0, 1], m[1, 1])
    return roll, pitch, yaw


def matrix_from_euler_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rotation_flu_enu_to_frd_ned(q_xyzw: Sequence[float]) -> np.ndarray:
    """``R_ned_frd`` (FRD body vectors -> NED) from a ROS orientation (FLU body in ENU)."""
    return R_NED_ENU @ quat_to_matrix(q_xyzw) @ R_FLU_FRD


def attitude_enu_to_ned(q_xyzw: Sequence[float]) -> tuple[float, float, float]:
    """MAVLink ``(roll, pitch, yaw)`` (rad, FRD in NED) of a ROS orientation (FLU in ENU).

    The same as ``euler_zyx_from_matrix(rotation_flu_enu_to_frd_ned(q))``, written out in
    scalars because it runs for every pose (numpy's per-call overhead is 10x the work):
    ``R_ned_frd = R_NED_ENU @ R @ R_FLU_FRD`` takes R's rows in the order (1, 0, 2) with
    signs (+, +, -) and negates its columns 1 and 2.
    """
    x, y, z, w = (float(c) for c in q_xyzw)
    n2 = x * x + y * y + z * z + w * w
    if not math.isfinite(n2) or n2 < 1e-18:
        raise ValueError(f"not a rotation quaternion: {tuple(q_xyzw)}")
    s = 2.0 / n2
    r00, r10, r20 = 1 - s * (y * y + z * z), s * (x * y + z * w), s * (x * z - y * w)
    r21, r22 = s * (y * z + x * w), 1 - s * (x * x + y * y)
    m00, m10, m20, m21, m22 = r10, r00, -r20, r21, r22  # the elements of R_ned_frd that Z-Y-X Euler needs
    pitch = math.asin(max(-1.0, min(1.0, -m20)))
    if math.cos(pitch) > _GIMBAL_LOCK_COS:
        return math.atan2(m21, m22), pitch, math.atan2(m10, m00)
    return euler_zyx_from_matrix(rotation_flu_enu_to_frd_ned(q_xyzw))


def attitude_ned_to_enu(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ROS quaternion ``(x, y, z, w)`` (FLU in ENU) of MAVLink Euler angles (FRD in NED)."""
    return matrix_to_quat(R_NED_ENU @ matrix_from_euler_zyx(roll, pitch, yaw) @ R_FLU_FRD)


def wrap_pi(angle: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------- covariance
def euler_rate_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``E`` with ``omega_world = E @ (d_roll, d_pitch, d_yaw)`` for Z-Y-X Euler angles."""
    del roll  # the world-frame map does not depend on roll
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def euler_rate_matrix_inverse(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``E^-1`` in closed form (``d(roll, pitch, yaw) = E^-1 @ omega_world``); pseudo-inverse near gimbal lock."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    if abs(cp) <= 1e-3:
        return np.linalg.pinv(euler_rate_matrix(roll, pitch, yaw))
    cy, sy = math.cos(yaw), math.sin(yaw)
    tp = sp / cp
    return np.array([[cy / cp, sy / cp, 0.0], [-sy, cy, 0.0], [cy * tp, sy * tp, 1.0]])


def pose_covariance_enu_to_ned(cov_enu: np.ndarray | Sequence[float],
                               rpy_ned: tuple[float, float, float]) -> np.ndarray:
    """Rotate a ROS 6x6 pose covariance (ENU, fixed-axis rotations) into MAVLink terms.

    ``rpy_ned`` is the attitude the covariance belongs to (from :func:`attitude_enu_to_ned`);
    the result is the 6x6 covariance of NED ``(x, y, z, roll, pitch, yaw)``. Near gimbal
    lock (|pitch| -> 90 deg) roll and yaw are not separable; the pseudo-inverse is used.
    """
    c = np.asarray(cov_enu, dtype=float).reshape(6, 6)
    c = 0.5 * (c + c.T)
    e_inv = euler_rate_matrix_inverse(*rpy_ned)
    t = np.zeros((6, 6))
    t[:3, :3] = R_NED_ENU
    t[3:, 3:] = e_inv @ R_NED_ENU
    out = t @ c @ t.T
    return 0.5 * (out + out.T)


def position_covariance_enu_to_ned(cov3_enu: np.ndarray) -> np.ndarray:
    """Rotate a 3x3 world-vector covariance (position or velocity) ENU -> NED."""
    c = np.asarray(cov3_enu, dtype=float).reshape(3, 3)
    return R_NED_ENU @ c @ R_NED_ENU.T


def pack_upper_triangle(cov6: np.ndarray) -> list[float]:
    """MAVLink's 21 floats: the upper triangle of a 6x6 matrix, row-major.

    Index of the diagonal elements: x 0, y 6, z 11, roll 15, pitch 18, yaw 20.
    """
    c = np.asarray(cov6, dtype=float).reshape(6, 6)
    return [float(c[i, j]) for i, j in UPPER_TRIANGLE_6]


def unpack_upper_triangle(packed: Sequence[float]) -> np.ndarray:
    """The symmetric 6x6 matrix from MAVLink's 21-element upper triangle."""
    if len(packed) != len(UPPER_TRIANGLE_6):
        raise ValueError(f"expected 21 elements, got {len(packed)}")
    c = np.zeros((6, 6))
    for (i, j), v in zip(UPPER_TRIANGLE_6, packed, strict=True):
        c[i, j] = c[j, i] = float(v)
    return c
