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
:mod:`rpa_vps.vps.pose`). They are carried through the chain by an unscented transform
(:func:`unscented_covariance`; the planar problem's two modes each mapped exactly), so the
weakly observed rotation of a small target at range shows up, as it must, as position
uncertainty of the vehicle (lever arm = the range), curvature included.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import (  # noqa: F401  (re-exported)
    CAMERA_DOWN_RPY_DEG,
    CAMERA_FORWARD_RPY_DEG,
    matrix_from_euler_zyx,
    so3_exp,
    so3_exp_many,
    so3_log_many,
)

from rpa_camera.target import ChessboardTarget
from rpa_vps.vps.pose import pose_error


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
        """``T_target_in_map @ T_target_in_cam^-1 @ T_base_in_cam``, in plain numpy (the covariance
        evaluates it a couple of dozen times a frame)."""
        A, B, R, t = self.T_target_in_map, self.T_base_in_cam, T_target_in_cam.R, T_target_in_cam.t
        AR = A.R @ R.T
        return Pose._raw(AR @ B.R, AR @ (B.t - t) + A.t)

    def errors_many(self, T_in: Pose, d6: np.ndarray, T_ref: Pose) -> np.ndarray:
        """``pose_error(vehicle(perturb(T_in, d)), T_ref)`` for each row ``d`` of ``d6`` (N, 6), vectorised."""
        A, B = self.T_target_in_map, self.T_base_in_cam
        Rs = so3_exp_many(d6[:, 3:]) @ T_in.R
        ts = T_in.t + d6[:, :3]
        AR = A.R @ np.transpose(Rs, (0, 2, 1))
        Rv = AR @ B.R
        tv = np.einsum("nij,nj->ni", AR, B.t - ts) + A.t
        return np.hstack([tv - T_ref.t, so3_log_many(Rv @ T_ref.R.T)])

    def vehicle_with_cov(self, T_target_in_cam: Pose, cov_target_in_cam: np.ndarray,
                         mixture: tuple | None = None) -> tuple[Pose, np.ndarray]:
        """base_link in map and its covariance about it, by :func:`unscented_covariance`.

        ``mixture``: ``(w, (R_a, t_a), (R_b, t_b))``: the planar problem's other mode ``a`` (offset
        from the chosen one as ``a`` is from ``b``) with weight ``w``, which ``cov_target_in_cam``
        (the core, one mode's spread) does NOT contain (see :func:`rpa_vps.vps.pose.solve_pose`).
        The result is then the second moment about the published pose of the two-component
        mixture, each component mapped exactly: ``(1 - w) C(T) + w M(a)``, ``C(T)`` the core's
        vehicle covariance at the published mode and ``M(a)`` the second moment of the other
        mode's (its offset, its own spread), both by :func:`unscented_covariance`. A
        Jacobian at one mode cannot do it: far face-on the modes lie degrees apart, and the other
        mode's vehicle pose and spread turn by as much, centimetres into directions the image
        measures to millimetres.
        """
        out = self.vehicle(T_target_in_cam)
        cov = unscented_covariance(self.vehicle, T_target_in_cam, cov_target_in_cam, out, errors=self.errors_many)
        if mixture is not None:
            w, (Ra, ta), (Rb, tb) = mixture
            # the other mode, placed relative to the published one as a is to b
            Ta = _moved(T_target_in_cam, Pose(Ra, ta), Pose(Rb, tb))
            cov_a = unscented_covariance(self.vehicle, Ta, cov_target_in_cam, about=out, errors=self.errors_many)
            cov = (1.0 - w) * cov + w * cov_a
        return out, cov


def unscented_covariance(f, T_in: Pose, cov_in: np.ndarray, T_out: Pose | None = None,
                         about: Pose | None = None, errors=None) -> np.ndarray:
    """The covariance of ``f(T_in + e)`` about ``f(T_in)`` (``T_out``, or ``about`` when given: the
    second moment about another pose) for ``e ~ N(0, cov_in)``, to second order. ``errors``: an
    optional vectorised ``(T_in, d6 (N, 6), T_ref) -> pose_error(f(perturb(T_in, d)), T_ref)`` rows.

    Why not ``J C J^T``: inverting a pose turns the target's tilt error ``d`` into a camera
    position error on a sphere about the board, ``r d`` to first order and ``r d^2 / 2`` along the
    range to second. Seen face-on at range, ``d`` is a few degrees while the range itself is
    measured to a few millimetres, so the linearised covariance is a thin ellipsoid that the
    curved error leaves. Sigma points at ``+-sqrt(3)`` standard deviations along each principal
    axis, weighted 1/6 (the unscented transform with ``n + kappa = 3``: exact for the linear part
    and for the square terms of each principal direction; it misses the cross terms, e.g. 1/4 of
    the range variance when two tilts are equally uncertain) count that term; deviations are
    taken from ``f(T_in)``, the published pose, so its bias is included. At 4 m face-on with 3 deg
    of tilt uncertainty the Jacobian's covariance is 60x too small in its thinnest direction,
    this one within 0.96-1.32 of a Monte Carlo through the exact chain
    (test_vps_cov_propagation.py).
    """
    T_out = about if about is not None else (f(T_in) if T_out is None else T_out)
    c = 0.5 * (np.asarray(cov_in, dtype=np.float64) + np.asarray(cov_in, dtype=np.float64).T)
    w, V = np.linalg.eigh(c)
    S = V * np.sqrt(3.0 * np.clip(w, 0.0, None))  # columns: sqrt(3) sigma along each principal axis
    signs = np.repeat([[1.0], [-1.0]], 6, axis=1).T.reshape(12, 1)  # +s0, -s0, +s1, -s1, ...
    d6 = np.repeat(S.T, 2, axis=0) * signs
    if errors is not None:
        D = errors(T_in, d6, T_out)
    else:
        D = np.empty((12, 6))
        for k in range(12):
            p = f(perturb(T_in, d6[k]))
            D[k] = pose_error(p.R, p.t, T_out.R, T_out.t)
    out = D.T @ D / 6.0
    if about is not None:  # the centre point's weight, 1 - 12/6 = -1, times its deviation from ``about``
        c0 = f(T_in)
        d0 = pose_error(c0.R, c0.t, T_out.R, T_out.t)
        out -= np.outer(d0, d0)
    return 0.5 * (out + out.T)


def _moved(T: Pose, a: Pose, b: Pose) -> Pose:
    """``T`` moved by the pose difference ``a - b`` (the 6-vector convention below)."""
    return perturb(T, pose_error(a.R, a.t, b.R, b.t))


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
