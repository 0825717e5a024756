"""Non-smooth frame sequences: what a low-rate or jerky camera, a gust or a dropped link shows the VPS.

The canned trajectories of :mod:`rpa_sim.render.trajectory` are smooth and sampled at a steady
rate, so a tracker that predicts the next frame from the last two always finds the board where it
expected it. Real input is not like that. Each sequence here is a list of frame times and a
camera trajectory (``T_cam_in_target``, the target frame as world, as the canned ones) that may
jump between frames:

- ``jumps_5fps``: 5 fps, every frame a new view (blocks at 0.35-4 m, anywhere in the frame, tilted up
  to 35 deg, as far from the last as an aircraft gets in 0.2 s): a low-rate camera on a moving aircraft;
- ``dropped``: a smooth 30 fps sweep with every 3rd frame missing (a lossy link);
- ``jerk``: a slow drift at 30 fps with, every 10th frame, a turn of the camera that moves the board by
  1/3 of the frame width (a gust);
- ``return``: the board in view for 1 s, out of view for 1 s (the camera looks away), then back
  somewhere else, three times.

The views are drawn so that the whole printed board is in the frame of ``camera`` (checked through
the camera model), except ``return``'s looking-away frames. Pure functions of their arguments
(seeded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import rotation_angle, so3_exp, so3_log

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget

SEQUENCES = ("jumps_5fps", "dropped", "jerk", "return")


@dataclass(frozen=True)
class Sequence:
    """Frames at ``times_s`` of the camera at ``pose(t)`` (``T_cam_in_target``), piecewise constant
    where it jumps (the jump falls between two frames)."""

    name: str
    times_s: tuple[float, ...]
    knots_s: tuple[float, ...]
    """Start time of each segment; segment i holds from ``knots_s[i]``."""
    segments: tuple[object, ...]
    """One ``t -> Pose`` per segment (``T_cam_in_target``)."""

    def pose(self, t: float) -> Pose:
        i = max(0, int(np.searchsorted(self.knots_s, t, side="right")) - 1)
        return self.segments[i](t)  # type: ignore[operator]


def _view_pose(target: ChessboardTarget, camera: CameraModel, rng: np.random.Generator,
               range_m: tuple[float, float], max_tilt_deg: float) -> Pose:
    """A random camera pose (``T_cam_in_target``) whose image holds the whole printed board, turned at most
    60 deg about the optical axis from upright: a board whose colouring is symmetric under a half turn
    (the thesis's 7 x 5) cannot say which way round it is, and its first view is taken the upright
    way (:func:`rpa_vps.vps.detector.orient_corners`)."""
    w, h = camera.width, camera.height
    for _ in range(1000):
        d = float(math.exp(rng.uniform(math.log(range_m[0]), math.log(range_m[1]))))
        tilt = math.radians(max_tilt_deg) * rng.uniform(-1.0, 1.0, size=2)
        R = so3_exp([tilt[0], tilt[1], math.radians(rng.uniform(-60.0, 60.0))])
        u, v = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        ray = np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
        T = Pose(R, ray / np.linalg.norm(ray) * d - R @ target.center)
        if _fits(target, camera, T):
            return T.inverse()
    raise ValueError(f"no view of the board fits the frame at {range_m[0]:g}-{range_m[1]:g} m")


def _outline(target: ChessboardTarget) -> np.ndarray:
    """Points along the printed board's edge (border included) in the target frame."""
    x0, x1, y0, y1 = target.extent_m
    xs, ys = np.linspace(x0, x1, 5), np.linspace(y0, y1, 5)
    edge = [(x, y0) for x in xs] + [(x, y1) for x in xs] + [(x0, y) for y in ys] + [(x1, y) for y in ys]
    return np.array([(x, y, 0.0) for x, y in edge])


def _fits(target: ChessboardTarget, camera: CameraModel, T_target_in_cam: Pose, margin: float = 0.04) -> bool:
    """The whole printed board in front of the camera and inside the frame, ``margin`` of it clear."""
    p = T_target_in_cam.apply(_outline(target))
    if np.any(p[:, 2] <= 0.05):
        return False
    uv = np.asarray(camera.project(p), dtype=np.float64).reshape(-1, 2)
    w, h = camera.width, camera.height
    return bool((uv[:, 0] > margin * w).all() and (uv[:, 0] < (1 - margin) * w).all()
                and (uv[:, 1] > margin * h).all() and (uv[:, 1] < (1 - margin) * h).all())


def _const(pose: Pose):
    return lambda _t: pose


def jumps_5fps(target: ChessboardTarget, camera: CameraModel, n_frames: int = 48, seed: int = 1,
               ranges_m: tuple[float, ...] = (0.35, 0.5, 1.0, 2.0, 3.0, 4.0)) -> Sequence:
    """5 fps, a new random view every frame: ``n_frames`` split over blocks at ``ranges_m`` (+-10 %).
    Each view is anywhere in the frame, but no further from the last than a quick aircraft gets in
    0.2 s (0.6 m, 45 deg: well inside the pipeline's default jump gates of 5 m/s and 360 deg/s)."""
    rng = np.random.default_rng(seed)
    times = tuple(k / 5.0 for k in range(n_frames))
    knots = tuple(t - 0.1 if k else -math.inf for k, t in enumerate(times))
    views: list[Pose] = []
    for k in range(n_frames):
        r = ranges_m[min(k * len(ranges_m) // n_frames, len(ranges_m) - 1)]
        for _ in range(200):
            v = _view_pose(target, camera, rng, (0.9 * r, 1.1 * r), 35.0)
            if not views or (np.linalg.norm(v.t - views[-1].t) <= 0.6
                             and rotation_angle(v.R, views[-1].R) <= math.radians(45.0)):
                break
        views.append(v)
    return Sequence("jumps_5fps", times, knots, tuple(_const(v) for v in views))


def dropped(target: ChessboardTarget, camera: CameraModel, n_frames: int = 60, seed: int = 2,
            range_m: tuple[float, float] = (0.3, 4.0), fps: float = 30.0) -> Sequence:
    """A smooth sweep between two random views and back at ``fps``, every 3rd frame dropped."""
    rng = np.random.default_rng(seed)
    a, b = (_view_pose(target, camera, rng, range_m, 30.0) for _ in range(2))
    period = 2 * n_frames / fps

    def fn(t: float) -> Pose:
        s = 0.5 - 0.5 * math.cos(2 * math.pi * t / period)
        R = a.R @ so3_exp(s * so3_log(a.R.T @ b.R))
        return Pose(R, (1 - s) * a.t + s * b.t)

    times = tuple(k / fps for k in range(round(1.5 * n_frames)) if k % 3 != 2)[:n_frames]
    return Sequence("dropped", times, (-math.inf,), (fn,))


def jerk(target: ChessboardTarget, camera: CameraModel, n_frames: int = 60, seed: int = 3,
         range_m: tuple[float, float] = (0.5, 4.0), fps: float = 30.0, every: int = 10) -> Sequence:
    """A slow drift at ``fps``; every ``every``-th frame a gust turns the camera so that the board
    jumps by 1/3 of the frame width (left and right in turn; where the board is too wide for that, a
    new view), the board staying whole in the frame."""
    rng = np.random.default_rng(seed)
    times = tuple(k / fps for k in range(n_frames))
    knots: list[float] = [-math.inf]
    seg = _drift(_view_pose(target, camera, rng, range_m, 25.0), 0.0)
    segs: list[object] = [seg]
    sign = 1.0
    for k0 in range(every, n_frames, every):
        T_tc = seg(times[k0]).inverse()  # the target in the camera where the drift has got to
        c = T_tc.apply(target.center)
        u = camera.fx * c[0] / c[2]  # the board centre's offset from the principal point (px)
        for s in (sign, -sign):  # a third of the frame to one side, else to the other
            turn = math.atan2(u + s * camera.width / 3.0, camera.fx) - math.atan2(u, camera.fx)
            Q = so3_exp([0.0, -turn, 0.0])  # turning the camera about its y axis moves the board along x
            moved = Pose(Q @ T_tc.R, Q @ T_tc.t)
            if _fits(target, camera, moved):
                sign = -s
                break
        else:  # the board is too wide to move a third of the frame: a new view (a larger jump)
            moved = _view_pose(target, camera, rng, range_m, 25.0).inverse()
        knots.append(times[k0] - 0.5 / fps)
        seg = _drift(moved.inverse(), times[k0])
        segs.append(seg)
    return Sequence("jerk", times, tuple(knots), tuple(segs))


def return_after_gap(target: ChessboardTarget, camera: CameraModel, cycles: int = 3, seed: int = 4,
                     range_m: tuple[float, float] = (0.3, 4.0), fps: float = 30.0, gap_s: float = 1.0,
                     seen_s: float = 1.0) -> Sequence:
    """``cycles`` times: the board in view for ``seen_s`` (a slow drift), then the camera turned away for
    ``gap_s``; each return at a new view."""
    rng = np.random.default_rng(seed)
    period = seen_s + gap_s
    times = tuple(k / fps for k in range(round(cycles * period * fps)))
    knots: list[float] = []
    segs: list[object] = []
    away = Pose(so3_exp([0.0, math.radians(100.0), 0.0]), target.center + np.array([0.0, 0.0, -2.0]))
    for c in range(cycles):
        t0 = c * period
        knots += [t0 - 0.5 / fps if c else -math.inf, t0 + seen_s - 0.5 / fps]
        segs += [_drift(_view_pose(target, camera, rng, range_m, 30.0), t0), _const(away)]
    return Sequence("return", times, tuple(knots), tuple(segs))


def sequences(target: ChessboardTarget, camera: CameraModel, scale: float = 1.0) -> list[Sequence]:
    """The four sequences of the module docstring; ``scale`` < 1 shortens each (quick runs)."""
    return [jumps_5fps(target, camera, n_frames=max(12, round(48 * scale))),
            dropped(target, camera, n_frames=max(9, round(60 * scale))),
            jerk(target, camera, n_frames=max(20, round(60 * scale))),
            return_after_gap(target, camera, cycles=max(2, round(3 * scale)))]


def _drift(T_cam_in_target: Pose, t0: float, speed_mps: float = 0.05):
    """The camera drifting slowly along its own x from ``T_cam_in_target`` at ``t0``."""
    def fn(t: float) -> Pose:
        dx = speed_mps * (t - t0)
        return Pose(T_cam_in_target.R, T_cam_in_target.t + T_cam_in_target.R @ np.array([dx, 0.0, 0.0]))
    return fn
