"""Intrinsic calibration from detected chessboard views.

- ``pinhole``: ``cv2.calibrateCamera`` with ``plumb_bob`` distortion (k1, k2, p1, p2, k3).
- ``fisheye``: ``cv2.fisheye.calibrate`` (``equidistant``, k1..k4).

Each view's reprojection error is the RMS over its corners, as OpenCV's
``calibrateCameraExtended`` reports it. Outlier views are rejected iteratively: while
the worst view's error exceeds ``max(outlier_factor * median, outlier_min_px)``, it is
dropped and the camera re-calibrated (at most a quarter of the views, and never below
``min_views``). A rejected view keeps an error, measured against the final model.

``P`` is the new camera matrix of ``getOptimalNewCameraMatrix`` with ``alpha`` (0 =
only valid pixels in the rectified image), as ROS ``camera_calibration`` writes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from rpa_camera.calibration.coverage import ViewParams, view_params
from rpa_camera.calibration.detect import Detection
from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CalibrationError, CameraInfoError
from rpa_camera.target import ChessboardTarget

MODELS = ("pinhole", "fisheye")
HARD_MIN_VIEWS = 3
STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-9)


@dataclass(frozen=True)
class CalibrationConfig:
    model: str = "pinhole"
    fix_aspect_ratio: bool = False
    zero_tangent_dist: bool = False
    fix_k3: bool = False
    reject_outliers: bool = True
    outlier_factor: float = 3.0
    outlier_min_px: float = 1.0
    max_reject_fraction: float = 0.25
    min_views: int = HARD_MIN_VIEWS
    alpha: float = 0.0
    camera_name: str = "camera"

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise CalibrationError(f"unknown camera model '{self.model}' (choose from: {', '.join(MODELS)})")
        if not 0.0 <= self.alpha <= 1.0:
            raise CalibrationError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.outlier_factor <= 1.0 or self.outlier_min_px < 0:
            raise CalibrationError("outlier factor must be > 1 and the minimum threshold >= 0 px")
        if self.min_views < HARD_MIN_VIEWS:
            raise CalibrationError(f"at least {HARD_MIN_VIEWS} views are needed, min_views={self.min_views}")

    @property
    def distortion_model(self) -> str:
        return "equidistant" if self.model == "fisheye" else "plumb_bob"


@dataclass
class ViewResult:
    """One view of the set: where the board was, how well the model fits it."""

    name: str
    detection: Detection
    params: ViewParams
    error_px: float
    rvec: np.ndarray
    tvec: np.ndarray
    tilt_deg: float  # angle between the board normal and the optical axis
    distance_m: float  # camera to board centre
    used: bool = True
    note: str = ""


@dataclass
class CalibrationResult:
    camera: CameraModel
    rms_px: float
    views: list[ViewResult]
    target: ChessboardTarget
    config: CalibrationConfig
    iterations: int = 1
    # 1-sigma standard deviations from calibrateCameraExtended (pinhole only): fx fy cx cy k1 k2 p1 p2 k3
    intrinsics_std: dict[str, float] | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)

    @property
    def used_views(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    @property
    def rejected_views(self) -> list[ViewResult]:
        return [v for v in self.views if not v.used]

    @property
    def worst_view(self) -> ViewResult:
        return max(self.views, key=lambda v: v.error_px)


@dataclass
class _Fit:
    rms: float
    K: np.ndarray
    D: np.ndarray
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    errors: np.ndarray
    std: np.ndarray | None = None  # fx fy cx cy k1 k2 p1 p2 k3 (pinhole only)


def _check_views(views: Sequence[tuple[str, Detection]], target: ChessboardTarget) -> tuple[int, int]:
    if len(views) < HARD_MIN_VIEWS:
        raise CalibrationError(f"only {len(views)} view(s) with the board; at least {HARD_MIN_VIEWS} are needed "
                               "(10 or more for a trustworthy calibration)")
    sizes = {d.image_size for _, d in views}
    if len(sizes) > 1:
        raise CalibrationError(f"views of different image sizes: {sorted(sizes)}")
    for name, d in views:
        if tuple(d.pattern_size) != target.pattern_size or len(d.corners) != target.n_corners:
            raise CalibrationError(f"{name}: detection is for a {d.pattern_size[0]}x{d.pattern_size[1]} pattern, "
                                   f"the board is {target.inner_cols}x{target.inner_rows}")
    return next(iter(sizes))


def _errors(obj: np.ndarray, img: list[np.ndarray], K, D, rvecs, tvecs, fisheye: bool) -> np.ndarray:
    out = []
    for pts, r, t in zip(img, rvecs, tvecs, strict=True):
        proj = _project(obj, r, t, K, D, fisheye)
        out.append(math.sqrt(float(np.mean(np.sum((proj - pts) ** 2, axis=1)))))
    return np.array(out)


def _project(obj: np.ndarray, rvec, tvec, K, D, fisheye: bool) -> np.ndarray:
    if fisheye:
        p, _ = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), np.asarray(rvec, float).reshape(3, 1),
                                         np.asarray(tvec, float).reshape(3, 1), K, D.reshape(4, 1))
    else:
        p, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
    return p.reshape(-1, 2)


def _fit(obj: np.ndarray, img: list[np.ndarray], size: tuple[int, int], config: CalibrationConfig) -> _Fit:
    n = len(img)
    try:
        if config.model == "fisheye":
            flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
            objs = [obj.reshape(-1, 1, 3)] * n
            imgs = [p.reshape(-1, 1, 2) for p in img]
            rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(objs, imgs, size, np.eye(3), np.zeros((4, 1)),
                                                            flags=flags, criteria=_CRITERIA)
            D = np.asarray(D, float).reshape(4)
            std = None
        else:
            flags = 0
            K0 = np.eye(3)
            if config.fix_aspect_ratio:
                flags |= cv2.CALIB_FIX_ASPECT_RATIO
            if config.zero_tangent_dist:
                flags |= cv2.CALIB_ZERO_TANGENT_DIST
            if config.fix_k3:
                flags |= cv2.CALIB_FIX_K3
            objs = [obj.astype(np.float32)] * n
            imgs = [p.astype(np.float32).reshape(-1, 1, 2) for p in img]
            rms, K, D, rvecs, tvecs, std_int, _std_ext, _per_view = cv2.calibrateCameraExtended(
                objs, imgs, size, K0, np.zeros(5), flags=flags, criteria=_CRITERIA)
            D = np.asarray(D, float).reshape(-1)[:5]
            std = np.asarray(std_int, float).reshape(-1)[:9]
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"the calibration did not converge ({msg}); the views may be degenerate "
                               "(all the same pose, or the board too small)") from None
    rvecs = [np.asarray(r, float).reshape(3) for r in rvecs]
    tvecs = [np.asarray(t, float).reshape(3) for t in tvecs]
    K = np.asarray(K, float)
    errors = _errors(obj, img, K, D, rvecs, tvecs, config.model == "fisheye")
    return _Fit(float(rms), K, D, rvecs, tvecs, errors, std)


def _pose_against(obj: np.ndarray, pts: np.ndarray, K: np.ndarray, D: np.ndarray, fisheye: bool):
    if fisheye:
        und = cv2.fisheye.undistortPoints(pts.reshape(-1, 1, 2), K, D.reshape(4, 1)).reshape(-1, 2)
        _ok, r, t = cv2.solvePnP(obj, und, np.eye(3), None)
    else:
        _ok, r, t = cv2.solvePnP(obj, pts, K, D)
    return np.asarray(r, float).reshape(3), np.asarray(t, float).reshape(3)


def _new_camera_matrix(K: np.ndarray, D: np.ndarray, size: tuple[int, int], config: CalibrationConfig) -> np.ndarray:
    if config.model == "fisheye":
        return cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D.reshape(4, 1), size, np.eye(3),
                                                                      balance=config.alpha)
    ncm, _roi = cv2.getOptimalNewCameraMatrix(K, D, size, config.alpha)
    return ncm


def calibrate(views: Sequence[tuple[str, Detection]], target: ChessboardTarget,
              config: CalibrationConfig | None = None) -> CalibrationResult:
    """Calibrate from ``(name, detection)`` pairs; raises :class:`CalibrationError`."""
    config = config or CalibrationConfig()
    size = _check_views(views, target)
    obj = np.asarray(target.object_points, dtype=np.float64)
    img_all = [np.asarray(d.corners, dtype=np.float64).reshape(-1, 2) for _, d in views]
    used = list(range(len(views)))
    notes: dict[int, str] = {}
    max_reject = math.floor(config.max_reject_fraction * len(views))
    iterations = 0
    while True:
        iterations += 1
        fit = _fit(obj, [img_all[i] for i in used], size, config)
        if not config.reject_outliers or len(used) <= config.min_views or len(notes) >= max_reject:
            break
        med = float(np.median(fit.errors))
        worst = int(np.argmax(fit.errors))
        threshold = max(config.outlier_factor * med, config.outlier_min_px)
        if fit.errors[worst] <= threshold:
            break
        idx = used.pop(worst)
        notes[idx] = (f"rejected as an outlier: {fit.errors[worst]:.2f} px > {threshold:.2f} px "
                      f"(max of {config.outlier_factor:g} x median {med:.2f} px and {config.outlier_min_px:g} px)")

    fisheye = config.model == "fisheye"
    try:
        P = np.hstack([_new_camera_matrix(fit.K, fit.D, size, config), np.zeros((3, 1))])
        camera = CameraModel(size[0], size[1], fit.K, fit.D, config.distortion_model, config.camera_name, np.eye(3), P)
    except (CameraInfoError, cv2.error) as exc:
        raise CalibrationError(f"the calibration gave an invalid camera ({exc}); the views may be degenerate") from None

    pose_of = {i: (fit.rvecs[k], fit.tvecs[k], float(fit.errors[k])) for k, i in enumerate(used)}
    results = []
    centre = np.asarray(target.center, dtype=np.float64)
    for i, (name, det) in enumerate(views):
        if i in pose_of:
            r, t, err = pose_of[i]
        else:
            r, t = _pose_against(obj, img_all[i], fit.K, fit.D, fisheye)
            err = float(_errors(obj, [img_all[i]], fit.K, fit.D, [r], [t], fisheye)[0])
        R, _ = cv2.Rodrigues(r)
        tilt = math.degrees(math.acos(min(1.0, abs(float(R[2, 2])))))
        dist = float(np.linalg.norm(R @ centre + t))
        results.append(ViewResult(name, det, view_params(det.corners, det.pattern_size, size), err, r, t,
                                  tilt, dist, used=i in pose_of, note=notes.get(i, "")))
    std = None if fit.std is None else dict(zip(STD_NAMES, (float(x) for x in fit.std), strict=False))
    return CalibrationResult(camera, fit.rms, results, target, config, iterations, std)

