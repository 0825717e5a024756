"""The synthetic camera: camera model + target + trajectory + effects -> frames with ground truth."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import Target
from rpa_sim.errors import SimError
from rpa_sim.render.effects import Effects, apply_effects
from rpa_sim.render.renderer import Background, Renderer
from rpa_sim.render.trajectory import Trajectory, as_trajectory, fronto_distance_m, hover

REALTIME_HEADROOM = 0.8  # a frame must render within this fraction of its period
_ROUNDTRIP_TOL_PX = 1e-3


@dataclass(frozen=True)
class SimFrame:
    """One rendered frame and its exact ground truth.

    ``image``: (H, W, 3) uint8 bgr8. ``t``: the scene time (s) of the frame (mid-exposure).
    ``T_target_in_cam``: target frame in the camera optical frame at ``t`` (what solvePnP
    estimates). ``corners_px``: (N, 2) float64, ``cv2.projectPoints`` of the target's
    ``object_points`` through the camera's distortion, in the same order (NaN never; check
    ``corners_visible``). ``corners_visible``: (N,) bool, in front of the camera, inside the
    image and where the lens model is invertible. ``in_view``: the WHOLE printed board (border
    included) is visible.
    """

    image: np.ndarray
    t: float
    T_target_in_cam: Pose
    corners_px: np.ndarray
    corners_visible: np.ndarray
    in_view: bool

    @property
    def T_cam_in_target(self) -> Pose:
        """The camera optical frame's pose in the target frame (the 'motion capture' truth)."""
        return self.T_target_in_cam.inverse()

    @property
    def all_corners_visible(self) -> bool:
        return bool(np.all(self.corners_visible))


@dataclass(frozen=True)
class RenderTiming:
    """Measured time to make one frame (render + effects) on this machine, now."""

    median_s: float
    p90_s: float
    max_s: float
    n: int

    @property
    def max_fps(self) -> float:
        return 1.0 / self.median_s if self.median_s > 0 else math.inf

    def realtime_capable(self, fps: float, headroom: float = REALTIME_HEADROOM) -> bool:
        """Whether frames can be made at ``fps`` with ``headroom`` of the period to spare (p90)."""
        return self.p90_s <= headroom / fps


class SimCamera:
    """A synthetic camera looking at a chessboard target.

    ``trajectory`` is the camera optical frame's pose in the world (a Trajectory, a fixed Pose or
    a function ``t -> Pose``; default: :func:`~rpa_sim.render.trajectory.hover` at the distance where
    the board spans half the image width). ``target_pose`` is ``T_target_in_world`` (default
    identity: the world is the target frame). ``supersampling``, ``background``, ``black_dn``,
    ``white_dn`` and ``texel_px`` go to the :class:`Renderer`; ``effects`` to :func:`apply_effects`.
    """

    def __init__(self, camera: CameraModel, target: Target,
                 trajectory: Trajectory | Pose | Callable[[float], Pose] | None = None,
                 effects: Effects | None = None, supersampling: int = 2, background: Background | None = None,
                 target_pose: Pose | None = None, black_dn: float = 25.0, white_dn: float = 225.0,
                 texel_px: float | None = None) -> None:
        self.renderer = Renderer(camera, target, supersampling, background, black_dn, white_dn, texel_px)
        if trajectory is None:
            trajectory = hover(target, fronto_distance_m(target, camera.hfov_deg, 0.5))
        self.trajectory = as_trajectory(trajectory)
        self.effects = Effects() if effects is None else effects
        if not isinstance(self.effects, Effects):
            raise SimError(f"effects must be an Effects, got {type(self.effects).__name__}")
        self.target_pose = Pose.identity() if target_pose is None else target_pose
        if not isinstance(self.target_pose, Pose):
            raise SimError(f"target_pose must be a Pose, got {type(self.target_pose).__name__}")
        self._object_points = target.object_points

    @property
    def camera(self) -> CameraModel:
        return self.renderer.camera

    @property
    def target(self) -> Target:
        return self.renderer.target

    # ---- poses and ground truth --------------------------------------------------------------
    def pose_at(self, t: float) -> Pose:
        """``T_target_in_cam`` at time ``t``."""
        return self.trajectory.pose(t).inverse() @ self.target_pose

    def project(self, T_target_in_cam: Pose, points_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of target-frame points and whether each is visible (N,) bool."""
        cam = self.camera
        p = T_target_in_cam.apply(points_target)
        px = cam.project(p)
        front = p[:, 2] > 1e-6
        inside = ((px[:, 0] >= -0.5) & (px[:, 0] <= cam.width - 0.5)
                  & (px[:, 1] >= -0.5) & (px[:, 1] <= cam.height - 0.5))
        ok = front & inside & np.all(np.isfinite(px), axis=1)
        if np.any(ok):  # the distortion polynomial folds beyond its invertible region
            z = np.where(front, p[:, 2], 1.0)
            back = cam.undistort_points(np.where(ok[:, None], px, 0.0))
            ok &= np.linalg.norm((back - p[:, :2] / z[:, None]) * [cam.fx, cam.fy], axis=1) < _ROUNDTRIP_TOL_PX
        return px, ok

    def ground_truth(self, T_target_in_cam: Pose) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(corners_px, corners_visible, in_view)`` for a pose (see :class:`SimFrame`)."""
        corners, vis = self.project(T_target_in_cam, self._object_points)
        x0, x1, y0, y1 = self.target.extent_m
        n = 8  # points along each outline edge (a distorted edge bows out between its ends)
        s = np.linspace(0.0, 1.0, n, endpoint=False)
        edge = np.concatenate([np.column_stack([x0 + (x1 - x0) * s, np.full(n, y0)]),
                               np.column_stack([np.full(n, x1), y0 + (y1 - y0) * s]),
                               np.column_stack([x1 - (x1 - x0) * s, np.full(n, y1)]),
                               np.column_stack([np.full(n, x0), y1 - (y1 - y0) * s])])
        _, out_vis = self.project(T_target_in_cam, np.column_stack([edge, np.zeros(len(edge))]))
        return corners, vis, bool(np.all(out_vis) and np.all(vis))

    # ---- frames ---------------------------------------------------------------------------------
    def frame(self, t: float) -> SimFrame:
        """The frame of scene time ``t`` (s) along the trajectory (motion blur over the exposure)."""
        t = float(t)
        pose = self.pose_at(t)
        e = self.effects
        motion = (0.0, 0.0)
        if e.exposure_s > 0 and e.motion_blur == "exact":
            n = e.motion_samples
            ts = t + e.exposure_s * ((np.arange(n) + 0.5) / n - 0.5)
            grey = self.renderer.render_mean([self.pose_at(float(ti)) for ti in ts])
        else:
            grey = self.renderer.render(pose)
            if e.exposure_s > 0:
                motion = self._image_motion(t - e.exposure_s / 2, t + e.exposure_s / 2)
        return self._finish(grey, t, pose, motion)

    def frame_at_pose(self, T_target_in_cam: Pose, t: float = 0.0) -> SimFrame:
        """A frame of a given pose (no trajectory, so no motion blur from ``exposure_s``);
        ``t`` is only its stamp and noise key."""
        if not isinstance(T_target_in_cam, Pose):
            raise SimError(f"a pose must be a Pose, got {type(T_target_in_cam).__name__}")
        return self._finish(self.renderer.render(T_target_in_cam), float(t), T_target_in_cam, (0.0, 0.0))

    def _finish(self, grey: np.ndarray, t: float, pose: Pose, motion: tuple[float, float]) -> SimFrame:
        image = apply_effects(grey, self.effects, key=round(t * 1e6), motion_px=motion)
        corners, vis, in_view = self.ground_truth(pose)
        return SimFrame(image, t, pose, corners, vis, in_view)

    def _image_motion(self, t0: float, t1: float) -> tuple[float, float]:
        """Mean image displacement of the board's corners between ``t0`` and ``t1``."""
        a, va = self.project(self.pose_at(t0), self._object_points)
        b, vb = self.project(self.pose_at(t1), self._object_points)
        ok = va & vb
        if not np.any(ok):
            return (0.0, 0.0)
        d = (b[ok] - a[ok]).mean(axis=0)
        return (float(d[0]), float(d[1]))

    # ---- real time --------------------------------------------------------------------------
    def measure_render_time(self, n: int = 10, t0: float = 0.0, fps: float = 30.0) -> RenderTiming:
        """Time ``n`` frames (after one warm-up) along the trajectory from ``t0``, at ``fps`` spacing."""
        if n < 1:
            raise SimError(f"measure_render_time needs n >= 1, got {n}")
        self.frame(t0)
        ts = []
        for i in range(n):
            a = time.perf_counter()
            self.frame(t0 + (i + 1) / fps)
            ts.append(time.perf_counter() - a)
        arr = np.array(ts)
        return RenderTiming(float(np.median(arr)), float(np.percentile(arr, 90)), float(arr.max()), n)

    def realtime_capable(self, fps: float, n: int = 10) -> tuple[bool, RenderTiming]:
        """Measure now and say whether this camera can make ``fps`` frames per second in real time."""
        timing = self.measure_render_time(n, fps=fps)
        return timing.realtime_capable(fps), timing
