"""The VPS pipeline: detection, pose, gates and the track, one frame at a time (no ROS).

``VpsPipeline.process(gray, camera, stamp_s)`` returns a :class:`VpsResult` with the
target in the camera optical frame and base_link in ``map`` (each with its covariance),
the track state and the reset counter.

Track rules:

- ``lost`` at start. The first accepted pose makes the track ``acquired``.
- While ``acquired``, frames without an accepted pose *coast*: the track stays acquired
  (the ROI search keeps looking near the last pose) until ``track_timeout_s`` passes
  since the last accepted pose, then it becomes ``lost``.
- ``reset_counter`` increments when a track restarts discontinuously: each
  re-acquisition after ``lost``, and each forced re-initialisation after
  ``reinit_after`` consecutive jump-gated poses (the old track was wrong). It starts at
  0 and the first acquisition does not count; it wraps at 256 like MAVLink's.

Gates (a rejected pose is not published; ``rejected`` says why, a :class:`Rejection`):

- ``reprojection_error``: RMS reprojection error above ``max_reprojection_px``;
- ``position_jump`` / ``rotation_jump``: while acquired, the pose moved further than
  ``max_jump_m + max_speed_mps * dt`` plus what its turn explains, or turned more than
  ``max_jump_deg + max_rate_dps * dt`` since the last accepted pose. (A quick turn of the camera by
  theta, a gust, moves the target in the camera frame by up to ``|t| 2 sin(theta / 2)``: no jump.)
- ``pose``: the solver refused the corners (``rejected_detail`` says why).

The gates only check (:meth:`VpsPipeline._gate` changes nothing); the track's reaction to a
rejection (counting consecutive jumps, the forced re-initialisation) is decided after.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import rotation_angle

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import CharucoTarget, Target
from rpa_vps.vps.aiding import (
    AidingConfig,
    AidingGeometry,
    AidingState,
    Attitude,
    solve_pose_aided,
    tilt_consistency,
)
from rpa_vps.vps.charuco import CharucoDetector
from rpa_vps.vps.detector import ChessboardDetector, DetectorConfig, DetectorPath, orient_corners
from rpa_vps.vps.frames import FrameChain
from rpa_vps.vps.pose import CovarianceModel, NoiseHistory, PoseEstimate, solve_pose


class TrackState(StrEnum):
    """The track's state; the value is VpsStatus.track_state's text."""

    LOST = "lost"
    ACQUIRED = "acquired"


class Rejection(StrEnum):
    """Why the pipeline did not accept a detected board; the value names VpsStatus.rejected_reason
    and vps_node's ``rejected_<value>`` counter."""

    REPROJECTION_ERROR = "reprojection_error"
    POSITION_JUMP = "position_jump"
    ROTATION_JUMP = "rotation_jump"
    POSE = "pose"
    """The pose solver refused the corners (degenerate geometry, no solution)."""


JUMP_GATES = frozenset({Rejection.POSITION_JUMP, Rejection.ROTATION_JUMP})
"""Rejections that count towards the forced re-initialisation (``reinit_after``)."""


@dataclass(frozen=True)
class GateConfig:
    max_reprojection_px: float = 2.0
    max_jump_m: float = 0.15
    max_speed_mps: float = 5.0
    max_jump_deg: float = 20.0
    max_rate_dps: float = 360.0
    reinit_after: int = 5
    """Consecutive jump-gated poses after which the track restarts on the new pose."""


@dataclass(frozen=True)
class PipelineConfig:
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    gates: GateConfig = field(default_factory=GateConfig)
    covariance: CovarianceModel = field(default_factory=CovarianceModel)
    ambiguity_ratio: float = 1.5
    ambiguity_gap: float = 20.0
    track_timeout_s: float = 0.5
    aiding: AidingConfig = field(default_factory=AidingConfig)


@dataclass
class VpsResult:
    stamp_s: float
    detected: bool = False
    """A pose was found and accepted this frame."""
    track_state: TrackState = TrackState.LOST
    reset_counter: int = 0
    target_in_cam: Pose | None = None
    target_cov: np.ndarray | None = None
    vehicle_in_map: Pose | None = None
    vehicle_cov: np.ndarray | None = None
    reprojection_error_px: float = math.nan
    detector_path: DetectorPath | None = None
    """How the board was found (None: not found)."""
    rejected: StrEnum | None = None
    """Why the frame gave no pose although a board was seen: a :class:`Rejection`, or (vps_node) the
    reason the node refused its input. None when accepted or when no board was found."""
    rejected_detail: str = ""
    """More about ``rejected`` (the solver's message), for people."""
    estimate: PoseEstimate | None = None
    """The solver's output, also when a gate rejected it."""
    timing_ms: dict[str, float] = field(default_factory=dict)
    aiding: AidingState = AidingState.OFF
    """Whether the pose used the attitude prior (:mod:`rpa_vps.vps.aiding`), and if not why."""
    aiding_detail: str = ""

    @property
    def rejected_reason(self) -> str:
        """VpsStatus.rejected_reason's text: ``"<reason>"`` or ``"<reason>: <detail>"``, "" when none."""
        if self.rejected is None:
            return ""
        return f"{self.rejected}: {self.rejected_detail}" if self.rejected_detail else str(self.rejected)


class VpsPipeline:
    """One image stream's VPS state: detector, track and frame chain."""

    def __init__(self, target: Target, frames: FrameChain, config: PipelineConfig = PipelineConfig()) -> None:
        self.target = target
        self.frames = frames
        self.config = config
        self.detector = (CharucoDetector(target) if isinstance(target, CharucoTarget)
                         else ChessboardDetector(target, config.detector))
        self.state = TrackState.LOST
        self.reset_counter = 0
        self._ever_acquired = False
        self._last: PoseEstimate | None = None
        self._last_stamp = -math.inf
        self._last_corners: np.ndarray | None = None
        self._prev_corners: np.ndarray | None = None
        self._corner_dt = 0.0
        self._jump_rejects = 0
        self._object_points = target.object_points  # this frame's correspondences (ChArUco: a subset)
        self.noise = NoiseHistory(config.covariance.noise_window)
        """The running corner-noise estimate (kept across track resets: it belongs to the images)."""
        self.aiding_geometry = AidingGeometry(frames.T_target_in_map.R, frames.T_base_in_cam.R,
                                              config.aiding.tilt_sigma_rad)

    def reset(self) -> None:
        """Forget the track (the next pose is a new acquisition)."""
        if self.state == TrackState.ACQUIRED:
            self.state = TrackState.LOST
        self._last_corners = self._prev_corners = None
        self._jump_rejects = 0

    # ---- per frame --------------------------------------------------------------------------
    def process(self, gray: np.ndarray, camera: CameraModel, stamp_s: float,
                attitude: tuple[Attitude | None, AidingState] | None = None) -> VpsResult:
        """One frame. ``attitude``: the vehicle attitude at ``stamp_s`` and its lookup state
        (:meth:`rpa_vps.vps.aiding.AttitudeBuffer.at`); None = no aiding this frame."""
        t_start = time.perf_counter()
        cfg = self.config
        if self.state == TrackState.ACQUIRED and stamp_s - self._last_stamp > cfg.track_timeout_s:
            self.reset()
        predicted = self._predict(stamp_s) if self.state == TrackState.ACQUIRED else None
        det = self.detector.detect(gray, predicted)
        t_det = time.perf_counter()
        res = VpsResult(stamp_s=stamp_s)
        res.timing_ms.update(self.detector.last_timing_ms)
        res.timing_ms["detect"] = (t_det - t_start) * 1e3
        if det is not None:
            obj = getattr(det, "object_points", None)  # a ChArUco detection names its corners itself
            # the order nearest the last accepted corners, not the extrapolated prediction: after a jump (a
            # low frame rate, a gust) the extrapolation can turn the grid by half a turn, the last view cannot
            last = self._last_corners if predicted is not None else None
            corners = det.corners if obj is not None else orient_corners(det.corners, self.target, gray, last)
            self._object_points = self.target.object_points if obj is None else obj
            res.detector_path = det.path
            prior = self._last.R if self.state == TrackState.ACQUIRED and self._last is not None else None
            cov_model = self.noise.model(cfg.covariance)
            try:
                est = solve_pose(self._object_points, corners, camera, prior_R=prior,
                                 ambiguity_ratio=cfg.ambiguity_ratio, ambiguity_gap=cfg.ambiguity_gap,
                                 cov_model=cov_model)
            except (ValueError, np.linalg.LinAlgError) as exc:
                est = None
                res.rejected, res.rejected_detail = Rejection.POSE, str(exc)
            own_residuals = est.residuals_px if est is not None else None  # the image's alone, for the noise
            if est is not None and attitude is not None and cfg.aiding.enabled:
                est = self._aid(est, corners, camera, attitude, res, cov_model)
            res.timing_ms["pose"] = (time.perf_counter() - t_det) * 1e3
            if est is not None:
                res.estimate = est
                res.reprojection_error_px = est.rms_px
                rejected = self._gate(est, stamp_s)
                reinit = self._restarts_track(rejected)
                if rejected is not None and not reinit:
                    res.rejected = rejected
                    if rejected in JUMP_GATES:
                        self._jump_rejects += 1
                else:
                    self._accept(est, corners, stamp_s, reinit=reinit)
                    self.noise.add(own_residuals)
                    res.detected = True
                    res.target_in_cam = Pose(est.R, est.t)
                    res.target_cov = est.cov
                    res.vehicle_in_map, res.vehicle_cov = self.frames.vehicle_with_cov(
                        res.target_in_cam, est.extra.get("cov_core", est.cov), est.extra.get("mixture"))
        if not res.detected and self.state == TrackState.ACQUIRED and stamp_s - self._last_stamp > cfg.track_timeout_s:
            self.reset()
        res.track_state = self.state
        res.reset_counter = self.reset_counter
        res.timing_ms["total"] = (time.perf_counter() - t_start) * 1e3
        return res

    # ---- internals ------------------------------------------------------------------------------
    def _aid(self, est: PoseEstimate, corners: np.ndarray, camera: CameraModel,
             attitude: tuple[Attitude | None, AidingState], res: VpsResult,
             cov_model: CovarianceModel) -> PoseEstimate:
        """The attitude-aided pose, or ``est`` with ``res.aiding`` saying why not."""
        att, state = attitude
        if att is None or state != AidingState.AIDED:
            res.aiding = state if state != AidingState.AIDED else AidingState.MISSING
            return est
        geom = self.aiding_geometry
        # either planar mode may be the one the attitude agrees with
        alt = est.extra.get("alternative")
        chi2 = tilt_consistency(geom, est, att)
        if alt is not None:
            chi2 = min(chi2, tilt_consistency(geom, PoseEstimate(alt[0], alt[1], est.cov, est.rms_px,
                                                                 est.residuals_px), att))
        if not chi2 <= self.config.aiding.gate_chi2:
            res.aiding = AidingState.INCONSISTENT
            res.aiding_detail = f"tilt chi2 {chi2:.1f} > {self.config.aiding.gate_chi2:.1f}"
            return est
        try:
            # the other mode is refined too only when the image did not already rule it out
            contender = alt is not None and est.alternative_rms_px <= 3.0 * self.config.ambiguity_ratio * est.rms_px
            aided = solve_pose_aided(self._object_points, corners, camera, est, geom, att,
                                     cov_model, starts=[alt] if contender else None)
        except np.linalg.LinAlgError as exc:
            res.aiding, res.aiding_detail = AidingState.INCONSISTENT, f"aided solve failed: {exc}"
            return est
        aided.extra["tilt_chi2"] = chi2
        res.aiding = AidingState.AIDED
        return aided

    def _predict(self, stamp_s: float) -> np.ndarray | None:
        c = self._last_corners
        if c is None:
            return None
        if self._prev_corners is not None and self._prev_corners.shape == c.shape and self._corner_dt > 0:
            k = min((stamp_s - self._last_stamp) / self._corner_dt, 3.0)
            return c + k * (c - self._prev_corners)
        return c

    def _gate(self, est: PoseEstimate, stamp_s: float) -> Rejection | None:
        """The gate that refuses ``est`` at ``stamp_s``, None when it passes. A check only: nothing changes."""
        g = self.config.gates
        if not est.rms_px <= g.max_reprojection_px:
            return Rejection.REPROJECTION_ERROR
        if self.state != TrackState.ACQUIRED or self._last is None:
            return None
        dt = max(stamp_s - self._last_stamp, 0.0)
        # A turn of the camera by theta (a gust) moves the target in the camera frame by up to
        # |t| 2 sin(theta / 2): that much is no jump (theta itself is gated below). Not the camera's
        # position in the target frame: a planar pose's two modes put it metres apart far out.
        turn = 2.0 * math.sin(0.5 * min(rotation_angle(est.R, self._last.R), math.pi))
        allowed = g.max_jump_m + g.max_speed_mps * dt + float(np.linalg.norm(self._last.t)) * turn
        if np.linalg.norm(est.t - self._last.t) > allowed:
            return Rejection.POSITION_JUMP
        if math.degrees(rotation_angle(est.R, self._last.R)) > g.max_jump_deg + g.max_rate_dps * dt:
            return Rejection.ROTATION_JUMP
        return None

    def _restarts_track(self, rejected: Rejection | None) -> bool:
        """True when ``rejected`` is the ``reinit_after``-th jump-gated pose in a row: the old track was
        wrong and this pose starts a new one."""
        return rejected in JUMP_GATES and self._jump_rejects + 1 >= self.config.gates.reinit_after

    def _accept(self, est: PoseEstimate, corners: np.ndarray, stamp_s: float, reinit: bool) -> None:
        self._jump_rejects = 0
        if reinit or self.state == TrackState.LOST:
            if self._ever_acquired:
                self.reset_counter = (self.reset_counter + 1) % 256
            self._prev_corners = None
            self.state = TrackState.ACQUIRED
            self._ever_acquired = True
        else:
            self._prev_corners = self._last_corners
            self._corner_dt = stamp_s - self._last_stamp
        self._last = est
        self._last_stamp = stamp_s
        self._last_corners = corners
