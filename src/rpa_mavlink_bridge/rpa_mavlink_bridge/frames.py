"""The bridge's ENU -> NED covariance conversion (numpy only, no ROS).

The rotation math and the ROS ENU/FLU <-> MAVLink NED/FRD change of axes themselves
(``R_NED_ENU``, ``R_FLU_FRD``, ``enu_to_ned``, ``attitude_enu_to_ned``, Z-Y-X Euler angles)
live in :mod:`rpa_common.rotations`, the suite's one home for them; see its docstring for the
conventions (REP-103, MAVROS ``frame_tf``, MAVLink/ArduPilot).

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
from rpa_common.rotations import R_NED_ENU

UPPER_TRIANGLE_6 = tuple((i, j) for i in range(6) for j in range(i, 6))
"""(row, column) of each of the 21 packed elements, row-major upper triangle."""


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

    ``rpy_ned`` is the attitude the covariance belongs to (from :func:`rpa_common.rotations.attitude_enu_to_ned`);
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
