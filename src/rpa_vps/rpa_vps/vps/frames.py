"""The frames vps_node publishes in, and how a pose and its covariance move between them.

Frames (REP-103 / REP-105; see ``src/rpa_vps/docs/vps.md`` for the diagram):

- ``target``: OpenCV's object frame of the chessboard (:mod:`rpa_camera.target`): origin at the
  first inner corner, x along the columns, y along the rows, z *into* the board.
- ``board``: ENU-like and centred: origin at the centre of the inner-corner grid,
  x = target x, y = -target y, z = -target z (out of the printed face). A board lying
  face up on the ground with its columns pointing east has ``board`` = east-north-up.
- ``map``: the world frame vps_node publishes the vehicle in. ``T_board_in_map`` is a
  parameter (default identity: the board lies flat, face up, at the map origin).
- camera optical frame (z forward, x right, y down) and ``base_link`` (FLU), related by
  the camera extrinsics ``T_cam_in_base`` (a parameter).

The vehicle pose is ``T_base_in_map = T_board_in_map @ T_target_in_board @ T_cam_in_target
@ T_base_in_cam`` with ``T_cam_in_target = T_target_in_cam^-1`` from the pose solver.

Covariances are 6x6 in ROS order (x, y, z, roll, pitch, yaw), position in the parent
frame and a small rotation about the parent's fixed axes (left perturbation, as in
:mod:`rpa_vps.vps.pose`). They are carried through the chain with its Jacobian, so the
weakly observed rotation of a small target at range shows up, as it must, as position
uncertainty of the vehicle (lever arm = the range).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import matrix_from_euler_zyx, so3_exp

from rpa_camera.target import ChessboardTarget
from rpa_vps.vps.pose import pose_error

CAMERA_DOWN_RPY_DEG = (180.0, 0.0, -90.0)
"""Optical frame in base_link for a camera looking straight down, image top = vehicle front."""
CAMERA_FORWARD_RPY_DEG = (-90.0, 0.0, -90.0)
"""Optical frame in base_link for a camera looking forward along base_link x, image up = vehicle up."""


def pose_from_xyz_rpy_deg(xyz: Sequence[float], rpy_deg: Sequence[float]) -> Pose:
    """Pose from a position and REP-103 roll, pitch, yaw in degrees (``Rz(yaw) @ Ry(pitch) @ Rx(roll)``)."""
    r, p, y = (math.radians(float(a)) for a in rpy_deg)
    return Pose(matrix_from_euler_zyx(r, p, y), [float(v) for v in xyz])


def target_in_board(target: ChessboardTarget) -> Pose:
    """``T_target_in_board``: the board frame is centred, x kept, y and z flipped."""
    flip = np.diag([1.0, -1.0, -1.0])
    # p_board = flip @ (p_target - centre)
    return Pose(flip, -flip @ target.center)


class FrameChain:
    """Turns a target-in-camera pose (and covariance) into base_link-in-map."""

    def __init__(self, target: ChessboardTarget, T_cam_in_base: Pose, T_board_in_map: Pose | None = None) -> None:
        self.T_target_in_map = (T_board_in_map or Pose.identity()) @ target_in_board(target)
        self.T_base_in_cam = T_cam_in_base.inverse()

    def vehicle(self, T_target_in_cam: Pose) -> Pose:
        return self.T_target_in_map @ T_target_in_cam.inverse() @ self.T_base_in_cam

    def vehicle_with_cov(self, T_target_in_cam: Pose, cov_target_in_cam: np.ndarray,
                         mixture: tuple | None = None) -> tuple[Pose, np.ndarray]:
        """base_link in map and its covariance about it, by :func:`unscented_covariance`.

        ``mixture``: ``(w, (R_a, t_a), (R_b, t_b))``, a two-mode term ``w d d^T`` that
        ``cov_target_in_cam`` does NOT contain, with ``d`` the pose difference a - b (see
        :func:`rpa_vps.vps.pose.solve_pose`). Its vehicle counterpart is the difference of the two
        modes mapped exactly: planar modes lie degrees apart, where a Jacobian would put the other
        mode's vehicle pose off by centimetres in the directions the image measures to millimetres.
        """
        out = self.vehicle(T_target_in_cam)
        cov = unscented_covariance(self.vehicle, T_target_in_cam, cov_target_in_cam, out)
        if mixture is not None:
            w, (Ra, ta), (Rb, tb) = mixture
            va, vb = self.vehicle(Pose(Ra, ta)), self.vehicle(Pose(Rb, tb))
            d = pose_error(va.R, va.t, vb.R, vb.t)
            cov = cov + w * np.outer(d, d)
        return out, cov


def unscented_covariance(f, T_in: Pose, cov_in: np.ndarray, T_out: Pose | None = None) -> np.ndarray:
    """The covariance of ``f(T_in + e)`` about ``f(T_in)`` for ``e ~ N(0, cov_in)``, to second order.

    Why not ``J C J^T``: inverting a pose turns the target's tilt error ``d`` into a camera
    position error on a sphere about the board, ``r d`` to first order and ``r d^2 / 2`` along the
    range to second. Seen face-on at range, ``d`` is a few degrees while the range itself is
    measured to a few millimetres, so the linearised covariance is a thin ellipsoid that the
    curved error leaves (NEES/6 of 2-3 at 3.5-4 m on renders). Sigma points at ``+-sqrt(3)``
    standard deviations along each principal axis, weighted 1/6 (the unscented transform with
    ``n + kappa = 3``, exact for the second moment of a quadratic ``f`` of a Gaussian), count that
    term; deviations are taken from ``f(T_in)``, the published pose, so its bias is included.
    """
    T_out = f(T_in) if T_out is None else T_out
    c = 0.5 * (np.asarray(cov_in, dtype=np.float64) + np.asarray(cov_in, dtype=np.float64).T)
    w, V = np.linalg.eigh(c)
    S = V * np.sqrt(3.0 * np.clip(w, 0.0, None))  # columns: sqrt(3) sigma along each principal axis
    out = np.zeros((6, 6))
    for k in range(6):
        for sign in (1.0, -1.0):
            p = f(perturb(T_in, sign * S[:, k]))
            d = pose_error(p.R, p.t, T_out.R, T_out.t)
            out += np.outer(d, d) / 6.0
    return 0.5 * (out + out.T)


def perturb(T: Pose, d6: np.ndarray) -> Pose:
    """``T`` moved by the 6-vector ``[dp, dtheta]`` (position in the parent frame, fixed-axes rotation)."""
    return Pose._raw(so3_exp(d6[3:]) @ T.R, T.t + d6[:3])


def propagation_jacobian(f, T_in: Pose, T_out: Pose | None = None, eps: float = 1e-6) -> np.ndarray:
    """6x6 Jacobian of ``f`` (Pose -> Pose) in the perturbation convention above (central differences)."""
    T_out = f(T_in) if T_out is None else T_out
    J = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        plus = f(perturb(T_in, d))
        minus = f(perturb(T_in, -d))
        J[:, k] = (pose_error(plus.R, plus.t, T_out.R, T_out.t) - pose_error(minus.R, minus.t, T_out.R, T_out.t)) \
            / (2 * eps)
    return J
