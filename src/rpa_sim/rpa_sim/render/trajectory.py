"""Camera trajectories: the camera OPTICAL frame's pose in the world, ``T_cam_in_world(t)``.

A trajectory is anything with ``pose(t: float) -> Pose``. By default the world is the target
frame (see :mod:`rpa_camera.target`): a camera with identity orientation looks straight at the
front of the board, and a camera at ``(x, y, -d)`` is ``d`` metres in front of it. The canned
trajectories below are in that frame.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from rpa_common.geometry import Pose, interpolate, look_at
from rpa_common.rotations import so3_exp

from rpa_camera.target import ChessboardTarget
from rpa_sim.errors import SimError


@runtime_checkable
class Trajectory(Protocol):
    def pose(self, t: float) -> Pose:
        """``T_cam_in_world`` at time ``t`` (s)."""
        ...


@dataclass(frozen=True)
class Waypoint:
    """The camera pose at ``t_s``: ``position`` (3,) and ``orientation_xyzw`` in the world."""

    t_s: float
    position: tuple[float, float, float] | np.ndarray
    orientation_xyzw: tuple[float, float, float, float] | np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def as_pose(self) -> Pose:
        return Pose.from_quaternion(self.orientation_xyzw, self.position)


class WaypointTrajectory:
    """Piecewise interpolation of waypoints: linear in position, slerp in orientation.

    Times must increase strictly. Before the first and after the last waypoint the pose is
    held, unless ``loop`` (then time wraps modulo the span of the waypoints).
    """

    def __init__(self, waypoints: Sequence[Waypoint], loop: bool = False) -> None:
        if len(waypoints) < 1:
            raise SimError("a waypoint trajectory needs at least one waypoint")
        times = []
        poses = []
        for i, w in enumerate(waypoints):
            if not isinstance(w, Waypoint):
                raise SimError(f"waypoint {i} is a {type(w).__name__}, not a Waypoint")
            t = float(w.t_s)
            if not math.isfinite(t):
                raise SimError(f"waypoint {i} has a non-finite time {w.t_s!r}")
            if times and t <= times[-1]:
                raise SimError(f"waypoint times must increase strictly: waypoint {i} at {t} s "
                               f"follows {times[-1]} s")
            times.append(t)
            poses.append(w.as_pose())
        if loop and len(times) < 2:
            raise SimError("a looping waypoint trajectory needs at least two waypoints")
        self.times = times
        self.poses = poses
        self.loop = bool(loop)

    @property
    def duration_s(self) -> float:
        return self.times[-1] - self.times[0]

    def pose(self, t: float) -> Pose:
        times = self.times
        if self.loop:
            t = times[0] + (t - times[0]) % self.duration_s
        if t <= times[0]:
            return self.poses[0]
        if t >= times[-1]:
            return self.poses[-1]
        i = bisect.bisect_right(times, t) - 1
        s = (t - times[i]) / (times[i + 1] - times[i])
        return interpolate(self.poses[i], self.poses[i + 1], s)


class FunctionTrajectory:
    """Wraps any ``fn(t) -> Pose``."""

    def __init__(self, fn: Callable[[float], Pose], duration_s: float | None = None) -> None:
        if not callable(fn):
            raise SimError("a function trajectory needs a callable t -> Pose")
        self.fn = fn
        self.duration_s = duration_s

    def pose(self, t: float) -> Pose:
        p = self.fn(t)
        if not isinstance(p, Pose):
            raise SimError(f"the trajectory function returned a {type(p).__name__}, not a Pose")
        return p


class StaticTrajectory:
    """The same pose at every time."""

    def __init__(self, pose: Pose) -> None:
        if not isinstance(pose, Pose):
            raise SimError(f"a static trajectory needs a Pose, got {type(pose).__name__}")
        self._pose = pose
        self.duration_s = None

    def pose(self, t: float) -> Pose:
        return self._pose


def as_trajectory(obj: Trajectory | Pose | Callable[[float], Pose]) -> Trajectory:
    """A trajectory from a trajectory, a fixed Pose or a function of time."""
    if isinstance(obj, Pose):
        return StaticTrajectory(obj)
    if isinstance(obj, Trajectory):
        return obj
    if callable(obj):
        return FunctionTrajectory(obj)
    raise SimError(f"not a trajectory: {type(obj).__name__} (give a Trajectory, a Pose or a function t -> Pose)")


def _check_positive(**kw: float) -> None:
    for k, v in kw.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise SimError(f"{k} must be > 0, got {v!r}")


def fronto_distance_m(target: ChessboardTarget, hfov_deg: float, fill: float = 0.5) -> float:
    """Distance at which the board (border included) spans ``fill`` of the image width."""
    _check_positive(hfov_deg=hfov_deg, fill=fill)
    return target.size_m[0] / (fill * 2.0 * math.tan(math.radians(hfov_deg) / 2.0))


def hover(target: ChessboardTarget, distance_m: float, wobble_m: float = 0.01, wobble_deg: float = 1.0,
          period_s: float = 4.0) -> FunctionTrajectory:
    """Hovering ``distance_m`` in front of the board's centre, looking at it, with a small
    smooth wobble (sines of incommensurate frequencies) of ``wobble_m`` and ``wobble_deg``."""
    _check_positive(distance_m=distance_m, period_s=period_s)
    c = target.center
    w = 2.0 * math.pi / period_s

    def fn(t: float) -> Pose:
        d = wobble_m * np.array([math.sin(w * t), math.sin(1.3 * w * t + 1.0), 0.5 * math.sin(0.7 * w * t + 2.0)])
        a = math.radians(wobble_deg) * np.array([math.sin(1.1 * w * t + 0.5), math.sin(0.9 * w * t + 1.5),
                                                 math.sin(0.6 * w * t)])
        return Pose(so3_exp(a), c + np.array([0.0, 0.0, -distance_m]) + d)

    return FunctionTrajectory(fn)


def approach(target: ChessboardTarget, start_m: float, end_m: float, duration_s: float) -> WaypointTrajectory:
    """Straight along the optical axis towards the board's centre, from ``start_m`` to
    ``end_m`` in front of it, at constant speed over ``duration_s`` (then held)."""
    _check_positive(start_m=start_m, end_m=end_m, duration_s=duration_s)
    c = target.center
    return WaypointTrajectory([Waypoint(0.0, c + np.array([0.0, 0.0, -start_m])),
                               Waypoint(duration_s, c + np.array([0.0, 0.0, -end_m]))])


def circle(target: ChessboardTarget, radius_m: float, distance_m: float, period_s: float) -> FunctionTrajectory:
    """A circle of ``radius_m`` in a plane ``distance_m`` in front of the board, centred on its
    axis, always looking at the board's centre (image up = -y of the board)."""
    _check_positive(radius_m=radius_m, distance_m=distance_m, period_s=period_s)
    c = target.center
    w = 2.0 * math.pi / period_s

    def fn(t: float) -> Pose:
        eye = c + np.array([radius_m * math.cos(w * t), radius_m * math.sin(w * t), -distance_m])
        return look_at(eye, c, up=(0.0, -1.0, 0.0))

    return FunctionTrajectory(fn, duration_s=period_s)


def _ease(s: float) -> float:
    """0 -> 1 over ``s`` in [0, 1] with zero speed at both ends (half a cosine); clamped outside."""
    s = min(max(s, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * s)


def _gusts(t: float, w: float, phase: float) -> float:
    """A wind-like sway in [-1, 1]: three sines of incommensurate frequencies (no repeat in a flight)."""
    return (0.6 * math.sin(w * t + phase) + 0.3 * math.sin(2.37 * w * t + 2.0 * phase + 1.0)
            + 0.1 * math.sin(5.11 * w * t + 3.0 * phase + 2.0))


def landing(target: ChessboardTarget, start_height_m: float = 4.0, end_height_m: float = 0.15,
            duration_s: float = 20.0, offset_m: tuple[float, float] = (0.35, -0.25), sway_m: float = 0.12,
            yaw_deg: float = 60.0, yaw_sway_deg: float = 4.0, tilt_deg: float = 3.0,
            gust_period_s: float = 3.0) -> FunctionTrajectory:
    """A precision landing onto the pad (the board lying face up, the camera looking down at it).

    The height above the pad (``-z`` of the camera in the target frame) goes from ``start_height_m``
    to ``end_height_m`` over ``duration_s``, easing in and out (zero vertical speed at both ends),
    then holds. The camera starts ``offset_m`` (x, y) off the pad's centre and converges onto it
    with the same easing; on top, a wind-like sway of ``sway_m`` (scaled by the height over the
    start height, so it stays a similar share of the view), small roll/pitch of ``tilt_deg``, and a
    yaw (about the optical axis) turning ``yaw_deg`` over the descent plus a ``yaw_sway_deg`` wobble.
    Everything is smooth in ``t``; ``pose(t)`` is a pure function of ``t``.
    """
    _check_positive(start_height_m=start_height_m, end_height_m=end_height_m, duration_s=duration_s,
                    gust_period_s=gust_period_s)
    if end_height_m >= start_height_m:
        raise SimError(f"a landing descends: end_height_m ({end_height_m}) must be below start_height_m "
                       f"({start_height_m})")
    c = target.center
    ox, oy = (float(v) for v in offset_m)
    w = 2.0 * math.pi / gust_period_s

    def fn(t: float) -> Pose:
        e = _ease(t / duration_s)
        tt = min(max(t, 0.0), duration_s)  # the sway and yaw hold too once landed
        h = start_height_m + (end_height_m - start_height_m) * e
        sway = sway_m * h / start_height_m
        xy = (1.0 - e) * np.array([ox, oy]) + sway * np.array([_gusts(tt, w, 0.0), _gusts(tt, 0.83 * w, 1.3)])
        yaw = math.radians(yaw_deg * e + yaw_sway_deg * _gusts(tt, 0.61 * w, 2.1))
        tilt = math.radians(tilt_deg) * np.array([_gusts(tt, 1.7 * w, 0.4), _gusts(tt, 1.9 * w, 2.6), 0.0])
        R = so3_exp([0.0, 0.0, yaw]) @ so3_exp(tilt)
        return Pose(R, c + np.array([xy[0], xy[1], -h]))

    return FunctionTrajectory(fn, duration_s=duration_s)


def fast(target: ChessboardTarget, distance_m: float, sweep_m: float | None = None, period_s: float = 2.0,
         yaw_deg: float = 45.0, duration_s: float | None = None) -> FunctionTrajectory:
    """Agile small-copter motion ``distance_m`` in front of the board: quick lateral sweeps of
    ``sweep_m`` (default 0.3 x ``distance_m``) in x, and half of it in y at 1.7x the rate, one x sweep
    per ``period_s`` (peak speed ``2 pi sweep_m / period_s``), a +-10 % bob in distance, and a yaw
    about the optical axis of +-``yaw_deg`` at 1.3x the sweep rate (peak rate
    ``yaw_deg * 2.6 pi / period_s`` deg/s: about 180 deg/s by default). The camera keeps aiming
    at the board's centre (a gimballed or well-flown camera), so the board stays in view.
    Motion blur comes from the renderer's effects (``Effects.exposure_s``), not from here.
    """
    _check_positive(distance_m=distance_m, period_s=period_s)
    sweep = 0.3 * distance_m if sweep_m is None else float(sweep_m)
    c = target.center
    w = 2.0 * math.pi / period_s

    def fn(t: float) -> Pose:
        eye = c + np.array([sweep * math.sin(w * t), 0.5 * sweep * math.sin(1.7 * w * t + 0.7),
                            -distance_m * (1.0 + 0.1 * math.sin(0.9 * w * t + 1.9))])
        aim = look_at(eye, c, up=(0.0, -1.0, 0.0))
        yaw = math.radians(yaw_deg) * math.sin(1.3 * w * t)
        return Pose(aim.R @ so3_exp([0.0, 0.0, yaw]), eye)

    return FunctionTrajectory(fn, duration_s=duration_s)
