"""Planar-target pose: undistortion, IPPE, the two-fold ambiguity, LM refinement, covariance.

Conventions (all of :mod:`rpa_vps.vps`):

- A pose ``(R, t)`` maps target points into the camera optical frame,
  ``X_cam = R @ X_target + t`` (OpenCV's ``solvePnP`` convention; ``t`` is the target
  origin, its first inner corner, in the camera frame).
- A 6-vector pose error or covariance is in ROS order ``[x, y, z, roll, pitch, yaw]``:
  a position offset in the parent frame, then a small rotation about the parent's
  *fixed* axes, i.e. ``R_true = expm([dtheta]x) @ R_est`` (left perturbation). That is
  what ``geometry_msgs/PoseWithCovariance`` means by "rotation about X, Y, Z".

How the pose is found:

1. The corners are undistorted with the camera_info model (converged iteration, see
   :meth:`rpa_camera.camera_model.CameraModel.undistort_points`).
2. ``SOLVEPNP_IPPE`` on the undistorted points gives both solutions of the planar
   problem. When their reprojection errors are far apart, the better one wins. When they
   are close (a small or nearly fronto-parallel target, where the sign of the tilt is not
   observable above the noise: "ambiguous", see :func:`solve_pose`) the caller's prior, the
   tracked rotation, decides, so the published orientation does not flip between the two
   mirror tilts frame to frame.
3. Levenberg-Marquardt (``solvePnPRefineLM``) refines the chosen solution against the
   *distorted* corners through the full lens model, which is the maximum-likelihood pose
   for pixel noise.
4. The covariance is ``s^2 (J^T J)^-1`` with the analytic reprojection Jacobian ``J``
   (pixels per unit of the 6-vector above) and ``s^2`` the measured residual variance
   (``sum r^2 / (2N - 6)``), floored at ``sigma_floor_px`` and scaled by ``inflation``. The
   pipeline raises that floor to the median of the recent frames' own estimates
   (:class:`NoiseHistory`, ``noise_window`` frames): one frame's 64 degrees of freedom sometimes
   fit far below the true noise.
   An intrinsics term adds the pose scatter that the calibration's uncertainty (focal
   lengths, principal point) would cause, because a calibration error, or any error common
   to all corners, is a bias the residuals cannot see. The uncertainty is the calibration's
   own when it carries one (``intrinsics_sigma_px``, from calibrate_camera's report: OpenCV's
   ``stdDeviationsIntrinsics``; zero for a simulator's exact model), else the fallback
   ``focal_sigma_rel`` / ``principal_sigma_px``.
5. The planar likelihood has two modes, so the covariance is that of a two-component
   mixture about the chosen one: ``+ w d d^T`` with ``d`` the pose difference to the other
   mode and ``w`` its tempered likelihood weight, at least 1/4 when ambiguous (near
   fronto-parallel the two modes merge into one flat minimum whose curvature understates
   the tilt uncertainty; the unrefined IPPE pair then gives ``d``).

The defaults were checked for consistency (NEES) on renders with blur, noise, JPEG and
motion blur, through a camera model from our own calibration: test/bench/bench_vps.py.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from rpa_common.rotations import rotation_angle, so3_log

from rpa_camera.camera_model import CameraModel


@dataclass(frozen=True)
class CovarianceModel:
    """How honest the covariance is made (see the module docstring)."""

    sigma_floor_px: float = 0.02
    """Lower bound on the per-axis corner noise; a perfect fit is never 'exact'."""
    inflation: float = 1.0
    """Factor on the variance, for correlated corner errors (blur, JPEG) the fit cannot see."""
    focal_sigma_rel: float = 0.001
    """1-sigma relative uncertainty of fx, fy from the calibration (0.001 = 0.1 %)."""
    principal_sigma_px: float = 0.1
    """1-sigma uncertainty of cx, cy in pixels. It also stands for any error common to all
    corners (a shift of the whole pattern in the image), which the residuals cannot see."""
    intrinsics_sigma_px: tuple[float, float, float, float] | None = None
    """The calibration's own 1-sigma uncertainty of fx, fy, cx, cy (px), as calibrate_camera reports it
    (``camera.std`` in its report JSON; OpenCV's ``stdDeviationsIntrinsics``). When given it replaces
    ``focal_sigma_rel`` and ``principal_sigma_px``, which are the fallback for a calibration that carries
    no uncertainty. All zero: an exact model (a simulator's true camera)."""
    mode_temper: float = 4.0
    """The likelihood ratio of the two planar modes is computed as if only 1 in this many
    residuals were independent (blur and JPEG correlate neighbouring corner errors)."""
    noise_window: int = 30
    """The pipeline floors a frame's corner noise at the median of the last this many frames' own
    estimates (:class:`NoiseHistory`); 0: this frame's residuals alone."""


class NoiseHistory:
    """The running corner-noise estimate: the median of the last ``window`` frames' per-axis residual
    sigmas (``sqrt(sum r^2 / (2N - 6))``, unfloored), a floor for the next frame's.

    One frame's residuals are a poor estimate of the corner noise: 35 corners give 64 degrees of
    freedom, and beyond ~1.75 m face-on a third of the frames fitted to 0.02-0.05 px against a typical
    0.15 px, with no smaller error (issue 21: NEES/6 median 6.5 on those frames). The noise changes
    with range, blur and light much more slowly than from frame to frame, so the recent frames'
    median is the better estimate, and the frame's own when it is larger (a blurred frame)."""

    def __init__(self, window: int) -> None:
        self._s: deque[float] = deque(maxlen=max(int(window), 1))
        self.window = int(window)

    def add(self, residuals_px: np.ndarray) -> None:
        r = np.asarray(residuals_px, dtype=np.float64).ravel()
        if self.window > 0 and r.size > 6:
            s = math.sqrt(float(r @ r) / (r.size - 6))
            if math.isfinite(s):
                self._s.append(s)

    def floor_px(self) -> float:
        """The median of the recent sigmas (0 before any, or with a window of 0)."""
        return float(np.median(self._s)) if self.window > 0 and self._s else 0.0

    def model(self, base: CovarianceModel) -> CovarianceModel:
        """``base`` with its floor raised to the running estimate."""
        f = self.floor_px()
        return replace(base, sigma_floor_px=f) if f > base.sigma_floor_px else base


@dataclass
class PoseEstimate:
    """A target pose in the camera optical frame with its 6x6 covariance."""

    R: np.ndarray
    t: np.ndarray
    cov: np.ndarray
    rms_px: float
    residuals_px: np.ndarray
    ambiguous: bool = False
    """True when IPPE's two solutions fitted about equally well (the prior chose)."""
    alternative_rms_px: float = math.nan
    """RMS reprojection error of the solution that was not taken."""
    sigma_px: float = math.nan
    """The per-axis corner noise used for the covariance."""
    flipped_by_prior: bool = False
    """True when the prior picked IPPE's second-best solution."""
    extra: dict = field(default_factory=dict)

    @property
    def rvec(self) -> np.ndarray:
        return cv2.Rodrigues(self.R)[0].reshape(3)

    @property
    def range_m(self) -> float:
        return float(np.linalg.norm(self.t))


def pose_error(R_est: np.ndarray, t_est: np.ndarray, R_true: np.ndarray, t_true: np.ndarray) -> np.ndarray:
    """The 6-vector ``[dx, dy, dz, droll, dpitch, dyaw]`` (estimate minus truth), fixed axes."""
    return np.concatenate([np.asarray(t_est, float).reshape(3) - np.asarray(t_true, float).reshape(3),
                           so3_log(R_est @ R_true.T)])


def nees(error6: np.ndarray, cov: np.ndarray) -> float:
    """Normalised estimation error squared ``e^T C^-1 e`` (expected value 6 when honest)."""
    e = np.asarray(error6, dtype=np.float64).reshape(6)
    return float(e @ np.linalg.solve(cov, e))


def _project(obj: np.ndarray, R: np.ndarray, t: np.ndarray, camera: CameraModel,
             jacobian: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    rvec = cv2.Rodrigues(R)[0]
    if camera.is_fisheye:
        pts, jac = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, t.reshape(3, 1), camera.K,
                                             camera.D.reshape(4, 1))
        # fisheye jacobian columns: f(2) c(2) k(4) r(3) t(3) alpha(1)
        jt = jac[:, 11:14] if jacobian else None
        jk = np.hstack([jac[:, 0:2], jac[:, 2:4]]) if jacobian else None
    else:
        pts, jac = cv2.projectPoints(obj, rvec, t.reshape(3, 1), camera.K, camera.dist_coeffs)
        # columns: r(3) t(3) f(2) c(2) dist(...)
        jt = jac[:, 3:6] if jacobian else None
        jk = jac[:, 6:10] if jacobian else None
    if not jacobian:
        return pts.reshape(-1, 2), None
    return pts.reshape(-1, 2), (jt, jk)


def reprojection_jacobian(obj: np.ndarray, R: np.ndarray, t: np.ndarray,
                          camera: CameraModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projected pixels (N, 2), ``J`` (2N, 6) w.r.t. ``[dt, dtheta]`` and ``J_K`` (2N, 4) w.r.t. fx fy cx cy.

    With ``X_c = expm([dtheta]x) R X + t + dt``: ``dX_c/d dt = I`` and
    ``dX_c/d dtheta = -[R X]x``, so the rotation block is ``J_t @ -[R X]x`` per point.
    """
    proj, (jt, jk) = _project(obj, R, t, camera, jacobian=True)
    rx = obj @ R.T  # (N, 3) rotated points
    jt3 = jt.reshape(-1, 2, 3)
    sk = np.zeros((len(rx), 3, 3))  # -[p]x for every rotated point
    sk[:, 0, 1], sk[:, 0, 2], sk[:, 1, 2] = rx[:, 2], -rx[:, 1], rx[:, 0]
    sk[:, 1, 0], sk[:, 2, 0], sk[:, 2, 1] = -rx[:, 2], rx[:, 1], -rx[:, 0]
    jth = np.einsum("nij,njk->nik", jt3, sk)
    J = np.concatenate([jt3, jth], axis=2).reshape(-1, 6)
    return proj, J, jk


def pose_covariance(obj: np.ndarray, R: np.ndarray, t: np.ndarray, camera: CameraModel,
                    residuals: np.ndarray, model: CovarianceModel = CovarianceModel()) -> tuple[np.ndarray, float]:
    """The 6x6 covariance (ROS order, fixed axes) and the per-axis noise sigma used."""
    _, J, JK = reprojection_jacobian(obj, R, t, camera)
    n = residuals.size  # 2N scalars
    dof = max(n - 6, 1)
    s2 = float(np.sum(residuals.astype(np.float64) ** 2) / dof)
    s2 = max(s2, model.sigma_floor_px ** 2) * model.inflation
    JtJ = J.T @ J
    info_inv = np.linalg.pinv(JtJ)
    cov = s2 * info_inv + intrinsics_covariance(info_inv, J, JK, camera, model)
    cov = 0.5 * (cov + cov.T)
    return cov, math.sqrt(s2)


def intrinsics_covariance(info_inv: np.ndarray, J: np.ndarray, JK: np.ndarray, camera: CameraModel,
                          model: CovarianceModel) -> np.ndarray:
    """The pose scatter (6x6) that the stated calibration uncertainty causes.

    A least-squares pose moves with the intrinsics ``k`` as ``d pose = -H^-1 J^T J_K d k``
    (``H = J^T J``; ``J``, ``J_K`` and ``H`` whitened alike or not at all, the factors cancel),
    so ``C = S C_k S^T`` with ``S = -H^-1 J^T J_K`` and ``C_k`` from the model.
    """
    sk = intrinsics_sigma(camera, model)
    if not np.any(sk > 0):
        return np.zeros((6, 6))
    S = -info_inv @ J.T @ JK
    return S @ np.diag(sk ** 2) @ S.T


def intrinsics_sigma(camera: CameraModel, model: CovarianceModel) -> np.ndarray:
    """The 1-sigma of fx, fy, cx, cy (px) the covariance uses: the calibration's own
    (``model.intrinsics_sigma_px``) when it has one, else the fallback ``focal_sigma_rel`` and
    ``principal_sigma_px``."""
    if model.intrinsics_sigma_px is not None:
        return np.asarray(model.intrinsics_sigma_px, dtype=np.float64).reshape(4)
    f, c = model.focal_sigma_rel, model.principal_sigma_px
    return np.array([f * camera.fx, f * camera.fy, c, c], dtype=np.float64)


def mixture_weight(gap: float, model: CovarianceModel) -> float:
    """The other planar mode's weight from the gap of the (whitened) sums of squares, its likelihood
    ratio tempered by ``model.mode_temper`` for correlated corner errors."""
    return 1.0 / (1.0 + math.exp(min(50.0, 0.5 * abs(gap) / max(model.mode_temper, 1.0))))


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1))))


def solve_pose(object_points: np.ndarray, image_points: np.ndarray, camera: CameraModel,
               prior_R: np.ndarray | None = None, ambiguity_ratio: float = 1.5, ambiguity_gap: float = 20.0,
               cov_model: CovarianceModel = CovarianceModel(), refine: bool = True) -> PoseEstimate:
    """Pose of a planar target from its (distorted) corner pixels; see the module docstring.

    ``object_points`` (N, 3) lie in the target's z = 0 plane; ``image_points`` (N, 2) are
    the detected corners in the raw (distorted) image. IPPE's two solutions are
    *ambiguous* when the worse one's RMS error is within ``ambiguity_ratio`` times the
    better one's and its sum of squared residuals exceeds the better one's by less than
    ``ambiguity_gap`` times the corner noise variance. Then ``prior_R``, the rotation the
    track expects, chooses between them.
    """
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 3)
    img = np.ascontiguousarray(image_points, dtype=np.float64).reshape(-1, 2)
    if obj.shape[0] != img.shape[0] or obj.shape[0] < 4:
        raise ValueError(f"need >= 4 matching points, got {obj.shape[0]} object and {img.shape[0]} image points")
    und = camera.undistort_points(img)  # normalised coordinates
    n_ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, und.reshape(-1, 1, 2), np.eye(3), None,
                                                flags=cv2.SOLVEPNP_IPPE)
    cands = []
    for rv, tv in zip(rvecs[:n_ok], tvecs[:n_ok], strict=True):
        R, t = cv2.Rodrigues(rv)[0], tv.reshape(3)
        cands.append(_candidate(obj, img, und, R, t, camera, False))
    if not cands:
        raise ValueError("IPPE found no pose")
    cands.sort(key=lambda c: c.ssr)
    ippe = list(cands)  # the unrefined pair
    if refine:
        # Refine the better solution; refine the other too when it is a contender, so the
        # choice and the mixture weight below compare like with like.
        cands[0] = _candidate(obj, img, und, cands[0].R, cands[0].t, camera, True)
        if len(cands) > 1 and cands[1].rms <= 3.0 * ambiguity_ratio * max(cands[0].rms, 1e-3):
            cands[1] = _candidate(obj, img, und, cands[1].R, cands[1].t, camera, True)
        cands.sort(key=lambda c: c.ssr)
    best, other = cands[0], (cands[1] if len(cands) > 1 else None)
    s2 = max(best.ssr / max(best.res.size - 6, 1), cov_model.sigma_floor_px ** 2) * cov_model.inflation
    gap = (other.ssr - best.ssr) / s2 if other is not None else math.inf
    ambiguous = flipped = False
    if other is not None and other.rms <= ambiguity_ratio * max(best.rms, 1e-3) and gap < ambiguity_gap:
        ambiguous = True
        if prior_R is not None and rotation_angle(other.R, prior_R) < rotation_angle(best.R, prior_R):
            best, other, flipped = other, best, True
    R, t, res = best.R, best.t, best.res
    cov, sigma = pose_covariance(obj, R, t, camera, res, cov_model)
    alt_rms = math.nan
    extra: dict = {"ssr_gap_sigma2": gap}
    if other is not None:
        alt_rms = other.rms
        # The planar likelihood is bimodal: add the other mode's spread (a two-component
        # mixture about the chosen mode), weighted by how plausible the image finds it
        # (the likelihood ratio, tempered for correlated corner errors) ...
        w = mixture_weight(gap, cov_model)
        d = pose_error(other.R, other.t, R, t)
        pair = ((other.R, other.t), (R, t))
        if ambiguous:
            # ... and no less than a quarter (a 1-sigma of half the separation) when the two fit
            # about equally well. Close to fronto-parallel LM merges the two into one flat
            # minimum whose curvature understates the spread, so the unrefined IPPE pair
            # measures the separation when it is the wider one.
            d_ippe = pose_error(ippe[1].R, ippe[1].t, ippe[0].R, ippe[0].t) if len(ippe) > 1 else d
            if np.linalg.norm(d_ippe[3:]) > np.linalg.norm(d[3:]):
                d, pair = d_ippe, ((ippe[1].R, ippe[1].t), (ippe[0].R, ippe[0].t))
            w = max(w, 0.25)
        extra.update(mixture_weight=w, mode_separation_deg=math.degrees(float(np.linalg.norm(d[3:]))),
                     alternative=(other.R, other.t))
        if w > 1e-6:
            # kept apart too: a frame chain maps the two modes exactly, not through a Jacobian
            extra.update(cov_core=cov, mixture=(w, *pair))
            cov = cov + w * np.outer(d, d)
    return PoseEstimate(R=R, t=t, cov=cov, rms_px=best.rms, residuals_px=res, ambiguous=ambiguous,
                        alternative_rms_px=alt_rms, sigma_px=sigma, flipped_by_prior=flipped, extra=extra)


@dataclass
class _Candidate:
    R: np.ndarray
    t: np.ndarray
    res: np.ndarray
    ssr: float
    rms: float


def _candidate(obj: np.ndarray, img: np.ndarray, und: np.ndarray, R: np.ndarray, t: np.ndarray,
               camera: CameraModel, refine: bool) -> _Candidate:
    if refine:
        R, t = _refine(obj, img, und, R, t, camera)
    proj, _ = _project(obj, R, t, camera)
    res = (img - proj).reshape(-1)
    return _Candidate(R, t, res, float(res @ res), _rms(res))


_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-10)


def _refine(obj: np.ndarray, img: np.ndarray, und: np.ndarray, R: np.ndarray, t: np.ndarray,
            camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    rvec = cv2.Rodrigues(R)[0]
    tvec = t.reshape(3, 1).copy()
    if camera.is_fisheye:  # refine on undistorted points (OpenCV's LM knows no fisheye model)
        rvec, tvec = cv2.solvePnPRefineLM(obj, und.reshape(-1, 1, 2), np.eye(3), None, rvec, tvec, _LM_CRITERIA)
    else:
        rvec, tvec = cv2.solvePnPRefineLM(obj, img.reshape(-1, 1, 2), camera.K, camera.dist_coeffs, rvec, tvec,
                                          _LM_CRITERIA)
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)
