"""The simulated camera as a source: :class:`rpa_sim.render.SimCamera` on a clock.

Frame ``k`` shows the scene at ``t_k = k / fps`` seconds after start and is stamped
``t0 + t_k`` (``t0``: the system time at the first frame), the instant it shows. Its
ground truth (:class:`rpa_sim.render.SimFrame`, with ``T_target_in_cam``) rides along in
:attr:`Frame.ground_truth`.

Timing (``timing``):

``realtime``
    A render thread works ahead (up to ``RENDER_AHEAD`` frames ready, so rendering overlaps
    publishing) and each frame is handed out at its instant: stamps and wall time agree.
    When a frame would be ready too late the renderer skips ahead to a tick it can make, and
    a frame that still misses its tick by more than half a period is dropped. Skipped and
    dropped ticks count as drops, with a warning: never a late frame under a wall-clock stamp.
``sim_time``
    Every tick is rendered; the stamp is the simulation clock, which falls behind wall time
    when rendering is slower than ``fps`` (the node then publishes ``/clock``, for consumers
    with ``use_sim_time``). ``sim lag s`` and ``real-time factor`` say by how much.
``auto`` (default)
    Time a few frames at start-up (:meth:`SimCamera.realtime_capable`): ``realtime`` when
    rendering fits in the period with headroom, else ``sim_time``, with a warning.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from rpa_common.errors import UserError
from rpa_common.log import Throttle
from rpa_common.params import Param, Renamed
from rpa_common.workers import Worker

from rpa_camera.camera_model import CameraModel
from rpa_camera.camera_sources.base import CameraSource, EventSink, Frame, OutputFormat
from rpa_camera.errors import CameraSourceError, TargetError
from rpa_camera.target import PAD_DEFAULTS, Target, target_from_params
from rpa_camera.target_params import TARGET_PARAMETERS
from rpa_sim.errors import SimError
from rpa_sim.render.camera import SimFrame

TRAJECTORIES = ("hover", "approach", "circle", "static", "landing", "fast", "sitl")
LANDING_START_M = 4.0  # the landing trajectory's start height when distance_m is 0
TIMINGS = ("auto", "realtime", "sim_time")
DEFAULT_SIZE = (1280, 720)
RENDER_AHEAD = 2  # frames rendered ahead of their tick (a render thread beside the publishing one)
DROP_WARNING_PERIOD_S = 5.0  # at most one "cannot keep up" event per this many seconds

# camera_node's parameters of the simulated camera (source:=sim; it declares them because this class is
# registered, rpa_camera.camera_sources.registry); their values come to SimSource, board_* as they are,
# sim_* without the prefix; target_type and charuco_* (the ChArUco pad, shared with vps_node) as they are.
PARAMETERS: tuple[Param | Renamed, ...] = (
    *TARGET_PARAMETERS,
    Param("board_inner_cols", 9, "simulated chessboard: inner corners along x", 2, 100),
    Param("board_inner_rows", 6, "simulated chessboard: inner corners along y", 2, 100),
    Param("board_square_size_m", 0.04, "simulated chessboard: square size (m)", 1e-4, 10.0),
    Param("board_border_m", -1.0, "simulated chessboard: white border around the squares (m); < 0: one square",
          max=10.0),
    Param("sim_hfov_deg", 70.0, "horizontal field of view of the simulated camera (deg)", 1.0, 170.0),
    Param("sim_distortion", [-0.25, 0.05, 0.0, 0.0, 0.0], "plumb_bob k1 k2 p1 p2 k3 of the simulated lens",
          length=5),
    Param("sim_trajectory", "hover", "camera motion", choices=TRAJECTORIES),
    Param("sim_distance_m", 0.0, "camera-board distance (m); 0: the board spans half the image width", 0.0, 1000.0),
    Param("sim_period_s", 10.0, "duration of approach and of landing / period of circle (s)", 0.1, 1e6),
    Param("sim_supersampling", 2, "samples per pixel per axis (anti-aliasing)", 1, 8),
    Param("sim_blur_sigma_px", 0.0, "Gaussian optical blur (px)", 0.0, 50.0),
    Param("sim_noise_sigma_dn", 0.0, "Gaussian sensor noise (DN)", 0.0, 255.0),
    Param("sim_jpeg_quality", 0, "JPEG compression quality, 0: off", 0, 100),
    Param("sim_exposure_s", 0.0, "exposure time for motion blur (s), 0: none", 0.0, 1.0),
    Param("sim_motion_blur", "kernel", "motion blur model", choices=("kernel", "exact")),
    Param("sim_seed", 0, "noise seed", min=0),
    Param("sim_timing", "auto", "realtime (drop ticks, never late), sim_time (every tick, sim clock, /clock) or auto",
          choices=TIMINGS),
    Param("sim_sitl_url", "", "sim_trajectory sitl: ArduCopter SITL's MAVLink port for the camera's truth "
          "(SIM_STATE), e.g. tcp:127.0.0.1:5762"),
    Param("sim_sitl_origin", [0.0, 0.0, 0.0], "sim_trajectory sitl: latitude, longitude (deg) and altitude AMSL (m) "
          "of the point above the pad's centre where the vehicle rests (map's origin)", length=3),
    Param("sim_sitl_pad_xyz_m", [0.0, 0.0, 0.0], "sim_trajectory sitl: the pad's centre in map (ENU, m): vps_node's "
          "board_xyz_m", length=3),
    Param("sim_lens_covered", False, "cover the simulated lens: frames go dark (a camera-loss test)", live=True),
    Renamed("sim_board_cols", "board_inner_cols"),
    Renamed("sim_board_rows", "board_inner_rows"),
    Renamed("sim_square_size_m", "board_square_size_m"),
    Renamed("sim_border_m", "board_border_m"),
)


class SimSource(CameraSource):
    """The synthetic camera (see the module doc for ``timing``).

    The camera is built at the output size (``width`` x ``height``; default 1280x720, one of
    them 0 keeps 16:9), a pinhole of ``hfov_deg`` with plumb_bob ``distortion`` (k1 k2 p1 p2 k3).
    The board has ``board_inner_cols`` x ``board_inner_rows`` inner corners of ``board_square_size_m``
    and a white border of ``board_border_m`` (< 0: one square); ``target_type="charuco"`` draws the
    ChArUco pad of the ``charuco_*`` keywords instead (:func:`rpa_camera.target.target_from_params`).
    ``trajectory``: ``hover`` (small wobble),
    ``static``, ``approach`` (from 2.5x to 0.8x ``distance_m`` over ``period_s``) or ``circle``
    (radius 0.3x ``distance_m``, one turn per ``period_s``), ``landing`` (from ``distance_m``, default
    4 m, down to 0.15 m above the board over ``period_s``, with offset, sway and yaw:
    :func:`rpa_sim.render.landing`) or ``fast`` (agile sweeps and yaw at ``distance_m``:
    :func:`rpa_sim.render.fast`); ``distance_m`` 0 puts the board at half the image width. The
    effects are those of :class:`rpa_sim.render.Effects`.
    """

    kind = "sim"
    PARAMETERS = PARAMETERS
    """camera_node's parameters of this source (see the registry, rpa_camera.camera_sources.registry)."""
    has_ground_truth = True
    """every frame carries its exact truth (camera_node publishes camera/ground_truth/target_pose)"""
    camera_model_from = "the simulated camera's true model"
    opencv_threads = 1
    """camera_node runs OpenCV on one thread with this source: the renderer on one core, the other left free"""

    def __init__(self, fps: float = 30.0, output: OutputFormat | None = None, on_event: EventSink | None = None, *,
                 board_inner_cols: int = 9, board_inner_rows: int = 6, board_square_size_m: float = 0.04,
                 board_border_m: float = -1.0,
                 hfov_deg: float = 70.0, distortion: Sequence[float] = (-0.25, 0.05, 0.0, 0.0, 0.0),
                 trajectory: str = "hover", distance_m: float = 0.0, period_s: float = 10.0,
                 supersampling: int = 2, blur_sigma_px: float = 0.0, noise_sigma_dn: float = 0.0,
                 jpeg_quality: int = 0, exposure_s: float = 0.0, motion_blur: str = "kernel", seed: int = 0,
                 timing: str = "auto", target_type: str = "chessboard", sitl_url: str = "",
                 sitl_origin: Sequence[float] = (0.0, 0.0, 0.0), sitl_pad_xyz_m: Sequence[float] = (0.0, 0.0, 0.0),
                 lens_covered: bool = False, **charuco: object) -> None:
        output = output or OutputFormat()
        w, h = output.width, output.height
        if not (w and h):
            w = w or (round(h * 16 / 9) if h else DEFAULT_SIZE[0])
            h = h or (round(w * 9 / 16) if output.width else DEFAULT_SIZE[1])
        super().__init__(OutputFormat(w, h, output.encoding), on_event)
        if not 0 < fps <= 1000:
            raise CameraSourceError(f"sim: fps must be in (0, 1000], got {fps:g}")
        if trajectory not in TRAJECTORIES:
            raise CameraSourceError(f"sim: unknown trajectory '{trajectory}' (known: {', '.join(TRAJECTORIES)})")
        if timing not in TIMINGS:
            raise CameraSourceError(f"sim: unknown timing '{timing}' (known: {', '.join(TIMINGS)})")
        self.fps = float(fps)
        self.period = 1.0 / self.fps
        self.trajectory_name = trajectory
        unknown = [k for k in charuco if k.removeprefix("charuco_") not in PAD_DEFAULTS or not k.startswith("charuco_")]
        if unknown:
            raise CameraSourceError(f"sim: unknown parameter(s) {', '.join(sorted(unknown))}")
        try:
            board = target_from_params({"target_type": target_type, "board_inner_cols": board_inner_cols,
                                        "board_inner_rows": board_inner_rows,
                                        "board_square_size_m": board_square_size_m,
                                        "board_border_m": board_border_m, **charuco})
            if trajectory == "sitl" and not sitl_url:
                raise SimError("sim_trajectory sitl needs sim_sitl_url (SITL's port for the camera's truth)")
            self.sim = _build(w, h, board, hfov_deg, distortion, trajectory, distance_m, period_s, supersampling,
                              blur_sigma_px, noise_sigma_dn, jpeg_quality, exposure_s, motion_blur, seed,
                              sitl=(sitl_url, sitl_origin, sitl_pad_xyz_m))
        except (SimError, TargetError, UserError) as exc:
            raise CameraSourceError(f"sim: {exc}") from None
        self.requested_timing = timing
        self.timing = timing
        self.timing_message = ""
        self.render_timing = None
        self._queue: queue.Queue = queue.Queue(maxsize=RENDER_AHEAD)
        self._thread: Worker | None = None
        self._k = 0  # the next tick to render (kept across render-thread restarts)
        self._t0_mono: float | None = None
        self._t0_ns = 0
        self._render_s = 0.0
        self._drop_warnings = Throttle(DROP_WARNING_PERIOD_S)
        self._behind_until = -math.inf
        self.lens_covered = bool(lens_covered)

    @property
    def description(self) -> str:
        w, h = self.output.width, self.output.height
        return f"simulated camera {w}x{h} @ {self.fps:g} fps ({self.trajectory_name}, {self.timing})"

    def camera_model(self) -> CameraModel:
        return self.sim.camera

    def set_live(self, name: str, value: object) -> None:
        if name == "lens_covered":
            self.lens_covered = bool(value)
            return
        super().set_live(name, value)

    def open(self) -> SimSource:
        if self.render_timing is not None:
            return self
        ok, t = self.sim.realtime_capable(self.fps)
        self.render_timing = t
        self._render_s = t.median_s
        with self._lock:
            self.stats.connected = True
            self.stats.extra["render ms"] = t.median_s * 1e3
            self.stats.extra["render max fps"] = t.max_fps
        budget = (f"{t.median_s * 1e3:.1f} ms median, {t.p90_s * 1e3:.1f} ms p90 per frame "
                  f"for a {self.period * 1e3:.1f} ms period")
        if self.timing == "auto":
            self.timing = "realtime" if ok else "sim_time"
        if not ok:
            if self.timing == "sim_time":
                self.timing_message = (f"sim: rendering cannot keep up with {self.fps:g} fps ({budget}, at most "
                                       f"{t.max_fps:.1f} fps): running on SIMULATED time (stamps from the sim clock, "
                                       "/clock published); it runs slower than wall time")
            else:
                self.timing_message = (f"sim: rendering cannot keep up with {self.fps:g} fps ({budget}): realtime "
                                       "timing will drop ticks (never publishes late frames)")
            self.on_event("warning", self.timing_message)
        else:
            self.on_event("info", f"sim: {budget}: {self.timing} timing")
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.stop(5.0)
        self._set_connected(False)

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        """The next frame at its instant (waits up to ``timeout_s`` for the renderer)."""
        if self.render_timing is None:
            self.open()
        if self._stop.is_set():
            return None
        if self._thread is None:
            self._start()
        self._check_failed()
        try:
            k, f = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        now = time.monotonic()
        due = self._due(k)
        realtime = self.timing == "realtime"
        if realtime and now > due + 0.5 * self.period:
            self._count_drops(1, "handed out too late")  # the consumer was slow: stale, not published
            return None
        if now < due:
            self._stop.wait(due - now)
            now = due
        elif now > due + 1e-3:
            with self._lock:
                self.stats.late += 1
        with self._lock:
            if realtime:
                self.stats.extra["behind"] = 1.0 if now < self._behind_until else 0.0
            else:
                lag = now - due
                self.stats.extra["sim lag s"] = lag
                self.stats.extra["real-time factor"] = (k * self.period) / max(now - self._t0_mono, 1e-9) if k else 1.0
                self.stats.extra["behind"] = 1.0 if lag > self.period else 0.0
        return self._emit(f.image, self._t0_ns + round(k * self.period * 1e9), k, ground_truth=f)

    # ---- the render-ahead thread -----------------------------------------------------------------
    def _start(self) -> None:
        # scene time 0 is when the first frame can be ready
        ahead = self._render_s + 0.25 * self.period if self.timing == "realtime" else 0.0
        self._t0_mono, self._t0_ns = time.monotonic() + ahead, time.time_ns() + round(ahead * 1e9)
        bind = getattr(self.sim.trajectory, "bind_clock", None)
        if bind is not None:  # a closed loop (SITL): scene time 0 is this wall time
            bind(self._t0_ns * 1e-9)
        self._thread = self._supervise("sim-render", self._render_loop, self._stop)

    def _due(self, k: int) -> float:
        assert self._t0_mono is not None
        return self._t0_mono + k * self.period

    def _render_loop(self, stop: threading.Event) -> None:
        """Render tick after tick into a queue of RENDER_AHEAD frames. In realtime timing, skip
        ahead to the first tick that can still be ready in time, and drop a frame that missed
        its tick; in sim_time timing, render every tick. Runs under :meth:`_supervise`: after an
        exception it is restarted and goes on from the tick after the one that failed."""
        realtime = self.timing == "realtime"
        k = self._k
        while not stop.is_set():
            if realtime:
                now = time.monotonic()
                first = math.ceil((now + self._render_s - self._t0_mono) / self.period - 0.1)
                if first > k:
                    self._count_drops(first - k, "skipped")
                    k = first
            self._k = k + 1  # a restart after an exception goes on after the tick that raised
            a = time.monotonic()
            try:
                f = self.sim.frame(k * self.period)
                if self.lens_covered:
                    f = covered(f)
            except Exception as exc:  # a renderer bug must not kill the thread silently
                self._error(f"sim: rendering frame {k} failed: {type(exc).__name__}: {exc}", "error")
                self._stop.wait(0.5)
                k += 1
                continue
            done = time.monotonic()
            self._render_s = 0.8 * self._render_s + 0.2 * (done - a)
            with self._lock:
                self.stats.captured += 1
                self.stats.extra["render ms"] = self._render_s * 1e3
            if realtime and done > self._due(k) + 0.5 * self.period:
                self._count_drops(1, "finished too late")
                k += 1
                continue
            while not self._stop.is_set():
                try:
                    self._queue.put((k, f), timeout=0.1)
                    break
                except queue.Full:
                    continue
            k += 1

    def _count_drops(self, n: int, why: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.stats.drops += n
            total = self.stats.drops
        self._behind_until = now + 2.0
        if self._drop_warnings.allow("behind"):
            self.timing_message = (f"sim: rendering ({self._render_s * 1e3:.1f} ms/frame) cannot keep up with "
                                   f"{self.fps:g} fps: {why} ticks, {total} dropped so far (no late frame is "
                                   "published; use sim_timing:=sim_time to render every tick)")
            self._error(self.timing_message)


def covered(f: SimFrame) -> SimFrame:
    """The frame a covered lens gives: near black, nothing of the target visible (its truth kept)."""
    return replace(f, image=np.full_like(f.image, 8), corners_visible=np.zeros_like(f.corners_visible), in_view=False)


def _build(w: int, h: int, board: Target, hfov: float,
           distortion: Sequence[float], trajectory: str, distance: float, period: float, ss: int, blur: float,
           noise: float, jpeg: int, exposure: float, motion_blur: str, seed: int,
           sitl: tuple = ("", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))) -> object:
    from rpa_sim.render import Effects, SimCamera, approach, circle, fast, fronto_distance_m, hover, landing
    from rpa_sim.render.trajectory import StaticTrajectory

    d = [float(x) for x in distortion]
    if len(d) != 5:
        raise SimError(f"distortion needs 5 plumb_bob coefficients (k1 k2 p1 p2 k3), got {len(d)}")
    cam = CameraModel.from_fov(w, h, hfov, D=d, camera_name="sim")
    dist = distance if distance > 0 else fronto_distance_m(board, hfov, 0.5)
    if trajectory == "hover":
        traj = hover(board, dist)
    elif trajectory == "static":
        traj = StaticTrajectory(hover(board, dist, wobble_m=0.0, wobble_deg=0.0).pose(0.0))
    elif trajectory == "approach":
        traj = approach(board, 2.5 * dist, 0.8 * dist, period)
    elif trajectory == "landing":
        traj = landing(board, start_height_m=distance if distance > 0 else LANDING_START_M, duration_s=period)
    elif trajectory == "fast":
        traj = fast(board, dist)
    elif trajectory == "sitl":
        from rpa_sim.sitl.trajectory import SitlTrajectory

        url, origin, pad_xyz = sitl
        traj = SitlTrajectory(board, url, origin, board_xyz_m=pad_xyz)
    else:
        traj = circle(board, 0.3 * dist, dist, period)
    effects = Effects(blur_sigma_px=float(blur), noise_sigma_dn=float(noise), jpeg_quality=int(jpeg),
                      exposure_s=float(exposure), motion_blur=motion_blur, seed=int(seed))
    return SimCamera(cam, board, traj, effects, supersampling=int(ss))
