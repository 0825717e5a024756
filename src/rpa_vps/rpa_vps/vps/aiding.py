"""Attitude-aided planar pose: the autopilot's roll and pitch as a prior inside the PnP solve (no ROS).

Why: a small planar target seen face-on observes its own tilt weakly (1 deg of tilt error at 3 m
moves the camera 5 cm), and that tilt error becomes vehicle position error through the lever arm
of the range. The autopilot knows which way is down to a fraction of a degree, and the board's
orientation in ``map`` is known (``board_rpy_deg``; ``map`` is gravity aligned, z up). With
gravity known in both frames only yaw and position are left to the image.

The solve (:func:`solve_pose_aided`) is one Levenberg-Marquardt over the same 6-vector
perturbation of the target-in-camera pose as :mod:`rpa_vps.vps.pose` (``[dt, dtheta]``, fixed
axes, left perturbation), minimising

    sum_i |(z_i - pi(R, t, X_i)) / sigma_px|^2  +  r_g(R)^T C_g^-1 r_g(R)

- the reprojection residuals whitened by the per-axis corner noise ``sigma_px`` (the unaided
  solve's, see :func:`rpa_vps.vps.pose.pose_covariance`), through the full lens model;
- ``r_g``, the tilt of base_link implied by the pose against the attitude's: the map's "up"
  seen in base_link, rotated into the attitude's world frame by the attitude; its horizontal
  components are the small rotation about the world's x and y axes that takes the attitude
  onto the estimate (yaw does not enter, so the attitude's heading and the map's may differ).
  ``C_g`` is the attitude's roll/pitch covariance (the 2x2 x/y block of the Imu orientation
  covariance, fixed axes in its world frame) plus ``tilt_sigma_rad^2`` for what else tilts the
  chain: the board's levelness, the camera mounting.

The covariance is the inverse of the stacked (whitened) normal matrix, plus the calibration
term of :func:`rpa_vps.vps.pose.intrinsics_covariance` propagated through the aided solve.
IPPE's two planar modes are both refined with the prior; the one the attitude agrees with wins
(the prior removes the two-fold ambiguity), and the other's spread is kept as in the unaided
solve only in proportion to its tempered likelihood.

:class:`AttitudeBuffer` keeps a short time-indexed history and gives the attitude at an image's
capture stamp (slerp between the bracketing samples). :func:`tilt_consistency` is the gate
that refuses the prior when the image and the attitude disagree (a chi-square on the tilt
difference, with both covariances).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

import numpy as np
from rpa_common.rotations import matrix_from_quaternion, skew, slerp, so3_exp, unit_quaternion

from rpa_camera.camera_model import CameraModel
from rpa_vps.vps.pose import (
    CovarianceModel,
    PoseEstimate,
    _project,
    _rms,
    intrinsics_covariance,
    mixture_weight,
    pose_error,
    reprojection_jacobian,
)

E_Z = np.array([0.0, 0.0, 1.0])

CHI2_2DOF_999 = 13.815510557964274
"""99.9 % quantile of chi-square with 2 degrees of freedom (-2 ln 0.001)."""


class AidingState(StrEnum):
    """Whether a frame's pose used the attitude, and if not why; vps_node counts ``aiding_<value>``."""

    AIDED = "aided"
    OFF = "off"
    MISSING = "missing"
    """No attitude received (or none with an orientation) around the image's stamp."""
    STALE = "stale"
    """The nearest attitude sample is further from the image's stamp than the allowed age."""
    INCONSISTENT = "inconsistent"
    """The image's own tilt and the attitude's differ beyond the chi-square gate."""


@dataclass(frozen=True)
class Attitude:
    """base_link's orientation in a gravity-aligned world (z up; its yaw is irrelevant here)."""

    stamp_s: float
    q_xyzw: np.ndarray
    tilt_cov: np.ndarray
    """2x2 covariance (rad^2) of the rotation about the world's x and y axes."""

    @cached_property
    def R(self) -> np.ndarray:
        return matrix_from_quaternion(self.q_xyzw)


def tilt_cov_from_imu(cov9, default_sigma_rad: float) -> np.ndarray | None:
    """The 2x2 roll/pitch block of a sensor_msgs/Imu ``orientation_covariance`` (row-major 3x3).

    ``cov[0] == -1`` means "no orientation" (REP-145): None. An all-zero covariance means
    "unknown": ``default_sigma_rad`` on each axis. A block that is not positive definite raises
    ValueError.
    """
    c = np.asarray(cov9, dtype=np.float64).reshape(3, 3)
    if c[0, 0] == -1.0:
        return None
    if not np.any(c):
        return np.eye(2) * default_sigma_rad ** 2
    b = 0.5 * (c[:2, :2] + c[:2, :2].T)
    if not np.all(np.isfinite(b)) or np.linalg.eigvalsh(b)[0] <= 0:
        raise ValueError(f"orientation covariance roll/pitch block is not positive definite: {b.tolist()}")
    return b


class AttitudeBuffer:
    """A short time-indexed attitude history; :meth:`at` interpolates at a stamp (slerp)."""

    def __init__(self, max_samples: int = 400) -> None:
        self._t: deque[float] = deque(maxlen=max_samples)
        self._s: deque[Attitude] = deque(maxlen=max_samples)

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        self._t.clear()
        self._s.clear()

    def add(self, att: Attitude) -> None:
        """Append a sample; one older than the newest (out of order) is inserted in place."""
        if self._t and att.stamp_s < self._t[-1]:
            items = sorted([*zip(self._t, self._s, strict=True), (att.stamp_s, att)], key=lambda p: p[0])
            items = items[-self._t.maxlen:] if self._t.maxlen else items
            self.clear()
            for t, a in items:
                self._t.append(t)
                self._s.append(a)
            return
        self._t.append(att.stamp_s)
        self._s.append(att)

    def at(self, stamp_s: float, max_age_s: float) -> tuple[Attitude | None, AidingState]:
        """The attitude at ``stamp_s`` and AIDED; or None and MISSING / STALE.

        Between two samples: slerp of the orientations and linear interpolation of the
        covariances, when the bracketing samples are within ``2 * max_age_s`` of each other.
        Outside the history (or across a gap): the nearest sample, if within ``max_age_s``.
        """
        if not self._t:
            return None, AidingState.MISSING
        ts = list(self._t)
        k = bisect.bisect_left(ts, stamp_s)
        if 0 < k < len(ts):
            a, b = self._s[k - 1], self._s[k]
            if b.stamp_s - a.stamp_s <= 2 * max_age_s:
                s = (stamp_s - a.stamp_s) / max(b.stamp_s - a.stamp_s, 1e-12)
                return Attitude(stamp_s, slerp(a.q_xyzw, b.q_xyzw, s),
                                (1 - s) * a.tilt_cov + s * b.tilt_cov), AidingState.AIDED
        near = min((self._s[j] for j in (k - 1, k) if 0 <= j < len(ts)), key=lambda a: abs(a.stamp_s - stamp_s))
        if abs(near.stamp_s - stamp_s) > max_age_s:
            return None, AidingState.STALE
        return Attitude(stamp_s, near.q_xyzw, near.tilt_cov), AidingState.AIDED


@dataclass(frozen=True)
class AidingGeometry:
    """The fixed rotations between the pose solver's frames and the attitude's."""

    R_target_in_map: np.ndarray
    """The target frame in the gravity-aligned map (``board_rpy_deg`` and the board's own frame)."""
    R_base_in_cam: np.ndarray
    """base_link in the camera optical frame (the inverse of the camera extrinsics)."""
    tilt_sigma_rad: float = math.radians(0.2)
    """1-sigma tilt error of the chain itself: board not level, camera mounting."""

    def base_in_map(self, R_target_in_cam: np.ndarray) -> np.ndarray:
        """base_link's orientation in map implied by a target-in-camera rotation."""
        return self.R_target_in_map @ R_target_in_cam.T @ self.R_base_in_cam


def tilt_residual(geom: AidingGeometry, R_target_in_cam: np.ndarray, att: Attitude) -> np.ndarray:
    """The small rotation (about the attitude's world x, y; rad) from the attitude to the pose's tilt."""
    up_in_base = geom.base_in_map(R_target_in_cam).T @ E_Z
    v = att.R @ up_in_base
    return np.array([v[1], -v[0]])


def _tilt_jacobian(geom: AidingGeometry, R: np.ndarray, att: Attitude) -> np.ndarray:
    """d tilt_residual / d [dt, dtheta] (2x6; the translation columns are zero).

    ``up_in_base = R_base_in_cam^T R R_target_in_map^T e_z``; with ``R -> expm([d]x) R`` it moves
    by ``R_base_in_cam^T (d x u)`` with ``u = R R_target_in_map^T e_z`` (map's up in the camera),
    i.e. ``-R_base_in_cam^T [u]x d``; the residual takes rows 1 and -0 of ``R_att`` times that.
    """
    u = R @ (geom.R_target_in_map.T @ E_Z)
    dv = att.R @ geom.R_base_in_cam.T @ -skew(u)
    Jp = np.zeros((2, 6))
    Jp[0, 3:], Jp[1, 3:] = dv[1], -dv[0]
    return Jp


def tilt_covariance_of(geom: AidingGeometry, est: PoseEstimate, att: Attitude) -> np.ndarray:
    """The 2x2 covariance of :func:`tilt_residual` from the pose estimate's own covariance."""
    Jp = _tilt_jacobian(geom, est.R, att)
    return Jp @ est.cov @ Jp.T


def tilt_consistency(geom: AidingGeometry, est: PoseEstimate, att: Attitude) -> float:
    """Chi-square (2 dof) of the unaided pose's tilt against the attitude, both covariances."""
    r = tilt_residual(geom, est.R, att)
    C = tilt_covariance_of(geom, est, att) + att.tilt_cov + np.eye(2) * geom.tilt_sigma_rad ** 2
    return float(r @ np.linalg.solve(C, r))


@dataclass
class _Fit:
    R: np.ndarray
    t: np.ndarray
    cost: float
    res_px: np.ndarray
    H: np.ndarray
    J: np.ndarray
    JK: np.ndarray


def _whitened_prior(geom: AidingGeometry, att: Attitude) -> np.ndarray:
    """W with W^T W = C_g^-1 (whitening of the tilt residual)."""
    C = att.tilt_cov + np.eye(2) * geom.tilt_sigma_rad ** 2
    return np.linalg.inv(np.linalg.cholesky(C))


def _aided_lm(obj: np.ndarray, img: np.ndarray, camera: CameraModel, R: np.ndarray, t: np.ndarray,
              geom: AidingGeometry, att: Attitude, sigma_px: float, iterations: int = 20) -> _Fit:
    W = _whitened_prior(geom, att)

    def cost_of(R, t) -> float:
        proj, _ = _project(obj, R, t, camera)
        r = (img - proj).reshape(-1)
        rp = W @ tilt_residual(geom, R, att)
        return float(r @ r) / sigma_px ** 2 + float(rp @ rp)

    lam = 1e-3
    cost = cost_of(R, t)
    for _ in range(iterations):
        proj, J, JK = reprojection_jacobian(obj, R, t, camera)
        r = (img - proj).reshape(-1) / sigma_px
        rp = W @ tilt_residual(geom, R, att)
        Jw, Jp = J / sigma_px, W @ _tilt_jacobian(geom, R, att)
        H = Jw.T @ Jw + Jp.T @ Jp
        g = Jw.T @ r - Jp.T @ rp
        for _ in range(10):
            delta = np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
            R2, t2 = so3_exp(delta[3:]) @ R, t + delta[:3]
            cost2 = cost_of(R2, t2)
            if cost2 < cost:
                break
            lam *= 10
        else:
            break  # no step lowers the cost: at the minimum
        R, t, gain, cost = R2, t2, cost - cost2, cost2
        lam = max(lam / 10, 1e-9)
        if gain < 1e-9 * max(cost, 1.0) or np.linalg.norm(delta) < 1e-10:
            break
    proj, J, JK = reprojection_jacobian(obj, R, t, camera)
    Jw, Jp = J / sigma_px, W @ _tilt_jacobian(geom, R, att)
    return _Fit(R, t, cost, (img - proj).reshape(-1), Jw.T @ Jw + Jp.T @ Jp, Jw, JK / sigma_px)


def solve_pose_aided(object_points: np.ndarray, image_points: np.ndarray, camera: CameraModel,
                     unaided: PoseEstimate, geom: AidingGeometry, att: Attitude,
                     cov_model: CovarianceModel | None = None,
                     starts: list[tuple[np.ndarray, np.ndarray]] | None = None) -> PoseEstimate:
    """The pose with the attitude prior (see the module docstring), from the unaided solve.

    ``starts``: further initial poses (IPPE's other mode); each is refined and the lowest total
    cost wins. The result's ``extra`` holds ``aided=True``, the tilt residual before and after
    (deg) and the prior's share of the cost.
    """
    cov_model = CovarianceModel() if cov_model is None else cov_model
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 3)
    img = np.ascontiguousarray(image_points, dtype=np.float64).reshape(-1, 2)
    sigma = unaided.sigma_px if math.isfinite(unaided.sigma_px) and unaided.sigma_px > 0 \
        else max(cov_model.sigma_floor_px, 0.1)
    fits = [_aided_lm(obj, img, camera, unaided.R, unaided.t, geom, att, sigma)]
    for R0, t0 in starts or []:
        fits.append(_aided_lm(obj, img, camera, R0, t0, geom, att, sigma))
    fits.sort(key=lambda f: f.cost)
    best = fits[0]
    info_inv = np.linalg.inv(best.H)
    cov = info_inv + intrinsics_covariance(info_inv, best.J, best.JK, camera, cov_model)
    extra: dict = {"aided": True,
                   "tilt_residual_deg_unaided": math.degrees(float(np.linalg.norm(tilt_residual(geom, unaided.R,
                                                                                                 att)))),
                   "tilt_residual_deg": math.degrees(float(np.linalg.norm(tilt_residual(geom, best.R, att))))}
    if len(fits) > 1:
        # the other mode, weighted by its tempered likelihood (as the unaided mixture)
        other = fits[1]
        gap = other.cost - best.cost
        w = mixture_weight(gap, cov_model)
        d = pose_error(other.R, other.t, best.R, best.t)
        extra.update(mixture_weight=w, cost_gap=gap)
        if w > 1e-6:
            extra.update(cov_core=0.5 * (cov + cov.T), mixture=(w, (other.R, other.t), (best.R, best.t)))
            cov = cov + w * np.outer(d, d)
    proj, _ = _project(obj, best.R, best.t, camera)
    res = (img - proj).reshape(-1)
    cov = 0.5 * (cov + cov.T)
    return PoseEstimate(R=best.R, t=best.t, cov=cov, rms_px=_rms(res), residuals_px=res, ambiguous=False,
                        alternative_rms_px=unaided.alternative_rms_px, sigma_px=sigma, extra=extra)


@dataclass(frozen=True)
class AidingConfig:
    enabled: bool = True
    max_age_s: float = 0.05
    """An attitude further than this from the image's stamp is stale."""
    gate_chi2: float = CHI2_2DOF_999
    """Refuse the prior when :func:`tilt_consistency` exceeds this (2 dof)."""
    tilt_sigma_rad: float = math.radians(0.2)


def attitude_from_imu(stamp_s: float, q_xyzw, orientation_covariance, default_sigma_rad: float) -> Attitude | None:
    """An :class:`Attitude` from a sensor_msgs/Imu's fields (None when it has no orientation).

    Raises ValueError for a quaternion that is not finite or far from unit length (> 1 %), or a
    covariance that is not positive definite.
    """
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(4)
    n = float(np.linalg.norm(q))
    if not np.all(np.isfinite(q)) or abs(n - 1.0) > 0.01:
        raise ValueError(f"orientation quaternion {q.tolist()} is not a unit quaternion")
    cov = tilt_cov_from_imu(orientation_covariance, default_sigma_rad)
    if cov is None:
        return None
    if not math.isfinite(stamp_s):
        raise ValueError(f"stamp {stamp_s} is not finite")
    return Attitude(float(stamp_s), unit_quaternion(q), cov)
