#!/usr/bin/env python3
"""bench_vps: the thesis rig (chapter 6) as a reproducible benchmark, our VPS beside the thesis pipeline.

Rig: the sim camera at 1280 x 720, 70 deg HFOV, a cheap plumb_bob lens (k1 = -0.25); a 7 x 5
inner-corner board of 28 mm squares in a cluttered scene; blur, sensor noise, JPEG at Wi-Fi
stream quality (50), motion blur over a 1/60 s exposure at the motion's speed, and a target
that wobbles as one carried by an aircraft does (+-2 deg, +-5 mm at 1.3 and 2.9 Hz).

The camera_info both pipelines use comes from OUR calibration tool (the ``calibrate_camera``
executable), run on a rendered calibration set (25 views of a 9 x 6, 40 mm board, same lens and
stream effects), not from the renderer's true intrinsics.

Runs (as in the thesis): an X approach 0.5 -> 4 m along the optical axis, Y and Z sweeps at
1.5 m, free 3-D motion, a downward-looking precision landing (board on the ground, 3 m -> 0.3 m),
and a stretch with the board out of view (for the cost of an empty frame).

Per frame, in the same process and on the same image: ours (:class:`rpa_vps.vps.VpsPipeline`:
tracked detector, undistortion, IPPE + LM, covariance) and the thesis's pipeline
(:func:`rpa_vps.vps.baseline.thesis_pose`: full-frame findChessboardCorners, no undistortion,
no subpixel refinement, iterative solvePnP).

Update rate and "frames processed" come from replaying each pipeline's measured per-frame
processing time against a 30 fps arrival schedule with the node's policy (a worker takes the
newest frame when it is free; older ones are dropped). Latency = processing time per frame.

Adversarial frames (issue 9): frames without a board that are expensive to search (uniform
noise, dense random checkers, gravel, real cluttered photos from the shared OpenCV data; see
:mod:`rpa_vps.vps.adversarial`) at 720p, 1080p and 1440p, each through a fresh pipeline (no
track: every search path may run), max and p95 ms per resolution against the goal of 100 ms;
beside it the plain OpenCV path (``findChessboardCorners`` on the full frame, as the thesis
did), in a child process per frame that is stopped after ``--adversarial-timeout-s``.

Writes bench_results/vps.json and bench_results/vps.png. ``--quick``: runs 3x faster, fewer
calibration views (about a quarter of the time). The machine is shared: timings are noisy.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from rpa_common.geometry import Pose, look_at
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Background, Effects, FunctionTrajectory, SimCamera, nonsmooth
from rpa_sim.render import trajectory as sim_trajectory
from rpa_vps.vps import FrameChain, VpsPipeline, nees, pose_error, pose_from_xyz_rpy_deg
from rpa_vps.vps import pose as vps_pose
from rpa_vps.vps.baseline import opencv_tutorial_pose, thesis_pose
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, CAMERA_FORWARD_RPY_DEG

ROOT = Path(__file__).resolve().parents[2]
FPS = 30.0
TRUE_CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.07, 0.0008, -0.0006, -0.012), camera_name="sky_viper")
BOARD = ChessboardTarget(7, 5, 0.028)
CALIB_BOARD = ChessboardTarget(9, 6, 0.04)
STREAM = dict(blur_sigma_px=0.8, noise_sigma_dn=2.5, jpeg_quality=50)
BINS_M = np.arange(0.5, 4.01, 0.5)  # bin centres; a bin spans +-0.25 m
BASELINES = {"base": thesis_pose, "tut": opencv_tutorial_pose}
"""The two baselines, run on the same frame with the same calibration: ``base`` the thesis's pipeline (weak),
``tut`` plain OpenCV done the tutorial's way (strong)."""
WHO = ("ours", "base", "tut")
LABEL = {"ours": "ours", "base": "thesis", "tut": "OpenCV tutorial"}
NOTES = (
    "the baselines run on the frame after ours, in the same process, on a fresh gray conversion; their "
    "latency is their own call's wall time.",
    "target error against the strong baseline (why ours may not beat it in a far bin): on squares under about "
    "10 px (beyond ~2.5 m here) both refine the corners with the same 5 px cornerSubPix half-window (ours: half "
    "the shorter square side, at least 5 px) and both minimise the same reprojection error (IPPE + LM against "
    "iterative solvePnP with the distortion), so they reach about the same pose: a tie within the frame-to-frame "
    "scatter, compared on the frames both found. A larger window (0.7 of the side) won on the straight approach "
    "but was 4x worse on the landing descent (0.19 vs 0.05 % of range at 2.5-3 m), so ours keeps 5 px there. "
    "Where ours is clearly ahead is detection (100 % against 64-96 % beyond 3 m) and the frames the tutorial "
    "needs the whole frame for (its p95 latency).",
    "landing_4m: below ~0.25 m above the pad the 7 x 5 chessboard overflows the frame and no chessboard "
    "detector can find it (path 'none', ~14 % of that run). Since issue 21 no frame is skipped on a "
    "prediction, so each of those frames runs the bounded search and it fails (~40-50 ms of CPU here, the "
    "whole frame at 100 000 px most of it; before, ~0.1 ms and the whole frame on 1 frame in 4). ChArUco "
    "(target_type charuco) is the pad for the last half metre.",
)
"""Written down with the measured figures (issue 15 item 7): why ours does not beat a baseline where it does not."""
THESIS_TABLE_6_8 = {0.5: 2.0, 1.0: 3.0, 1.5: 9.0, 2.0: 17.0}  # % difference vs Otus, thesis Table 6.8


# ---- trajectories (camera optical frame in the TARGET frame; the board faces -z) -------------------
def wobble(t: float) -> Pose:
    """The target's own motion on its aircraft: +-2 deg, +-5 mm."""
    a = np.radians(2.0) * np.array([math.sin(2 * math.pi * 1.3 * t), math.sin(2 * math.pi * 2.9 * t + 1.0),
                                    0.5 * math.sin(2 * math.pi * 1.7 * t + 2.0)])
    d = 0.005 * np.array([math.sin(2 * math.pi * 2.9 * t + 0.3), math.sin(2 * math.pi * 1.3 * t + 2.1), 0.0])
    return Pose(so3_exp(a), d)


def in_front(x: float, y: float, d: float, yaw_deg: float = 0.0) -> Pose:
    """Camera looking along +z (straight at the board face), at (x, y) off the board's centre, d in front."""
    c = BOARD.center
    return Pose(so3_exp([0.0, 0.0, math.radians(yaw_deg)]), c + np.array([x, y, -d]))


@dataclass
class Run:
    name: str
    duration_s: float
    path: object  # t -> nominal camera pose in the target frame
    landing: bool = False
    wobble: bool = True
    times_s: tuple[float, ...] | None = None
    """The frame times (None: every 1 / FPS s over ``duration_s``)."""

    def frame_times(self) -> list[float]:
        if self.times_s is not None:
            return list(self.times_s)
        return [k / FPS for k in range(round(self.duration_s * FPS))]

    def trajectory(self) -> FunctionTrajectory:
        def fn(t: float) -> Pose:
            p = self.path(t)
            return wobble(t).inverse() @ p if self.wobble else p
        return FunctionTrajectory(fn, duration_s=self.duration_s)


def make_runs(speed: float) -> list[Run]:
    def s(t_s: float) -> float:
        return t_s / speed

    def approach(t):
        return in_front(0.0, 0.0, 0.5 + 3.5 * min(t / s(14.0), 1.0))

    def y_sweep(t):
        return in_front(0.6 * math.sin(2 * math.pi * t / s(8.0)), 0.0, 1.5)

    def z_sweep(t):
        return in_front(0.0, 0.35 * math.sin(2 * math.pi * t / s(8.0)), 1.5)

    def free(t):
        u = t / s(15.0) * 2 * math.pi
        d = 1.5 + 0.9 * math.sin(u * 1.0 + 0.5)
        eye = BOARD.center + np.array([0.3 * d * math.sin(1.7 * u), 0.15 * d * math.sin(2.3 * u + 1.0), -d])
        aim = BOARD.center + np.array([0.1 * d * math.sin(3.1 * u), 0.08 * d * math.cos(2.7 * u), 0.0])
        return look_at(eye, aim, up=(0.0, -1.0, 0.0))

    def landing(t):
        f = min(t / s(12.0), 1.0)
        h = 3.0 - 2.7 * f
        drift = 0.25 * (1.0 - f)
        return in_front(drift * math.sin(3.0 * f * 2 * math.pi), drift * math.cos(2.0 * f * 2 * math.pi), h,
                        yaw_deg=10.0 * math.sin(2 * math.pi * t / s(6.0)))

    def away(t):
        return Pose(np.eye(3), BOARD.center + np.array([3.0 + 0.1 * t, 0.0, -1.0]))

    return [Run("x_approach", s(14.0), approach), Run("y_sweep", s(8.0), y_sweep), Run("z_sweep", s(8.0), z_sweep),
            Run("free_3d", s(15.0), free), Run("landing", s(12.0), landing, landing=True),
            Run("absent", s(3.0), away, wobble=False),
            # issue 15 item 6: the sim's own fast-motion and landing trajectories (rpa_sim.render.trajectory)
            Run("fast", s(9.0), sim_trajectory.fast(BOARD, 1.5).pose),
            Run("landing_4m", s(20.0), sim_trajectory.landing(BOARD, duration_s=s(20.0)).pose, landing=True)]


def nonsmooth_runs(quick: bool) -> list[Run]:
    """Issue 21 item 1: input that is not smooth (rpa_sim.render.nonsmooth): 5 fps views that jump, every 3rd
    frame dropped, a gust turning the camera by a third of the frame, the board back after 1 s away."""
    return [Run(f"ns_{q.name}", q.times_s[-1] + 1 / FPS, q.pose, wobble=False, times_s=q.times_s)
            for q in nonsmooth.sequences(BOARD, TRUE_CAMERA, scale=0.5 if quick else 1.0)]


MOTION_RUNS = ("fast", "landing_4m")
"""The runs whose latency per detector path is shown (goal: p95 <= 8 ms per frame)."""
LATENCY_GOAL_P95_MS = 8.0
STAGES = ("roi", "saddle", "clusters", "guided", "downscaled", "subpix", "detect", "pose", "covariance", "total")
"""Per-stage timing keys of VpsResult.timing_ms (and the bench's covariance hook); ``detect`` includes the
search stages and ``subpix``, ``pose`` includes ``covariance``."""


# ---- calibration through our own tool ----------------------------------------------------------------
def calibrate(n_views: int, workdir: Path) -> tuple[CameraModel, dict]:
    from rpa_common.ros2run import resolve_executable

    from rpa_camera.calibration.report import read_intrinsics_std
    from rpa_sim.calibration_views import render_set, varied_view_set

    sim = SimCamera(TRUE_CAMERA, CALIB_BOARD, effects=Effects(**STREAM, seed=11), supersampling=2,
                    background=Background("noise", seed=5))
    folder = workdir / "calib_views"
    folder.mkdir(parents=True, exist_ok=True)
    for name, img, _ in render_set(sim, varied_view_set(sim, n=n_views, seed=3)):
        cv2.imwrite(str(folder / f"{name}.png"), img)
    out = workdir / "camera_info.yaml"
    cmd = [str(resolve_executable("rpa_camera", "calibrate_camera")), str(folder), "--pattern", "9x6",
           "--square-size-m", "0.04", "-o", str(out), "--no-plots", "-q", "--camera-name", "sky_viper"]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or not out.exists():
        sys.exit(f"bench_vps: calibrate_camera failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    cam = CameraModel.load(out)
    info = {"views": n_views, "seconds": round(time.monotonic() - t0, 1), "yaml": out.read_text(),
            "fx_err_pct": 100 * (cam.fx / TRUE_CAMERA.fx - 1), "fy_err_pct": 100 * (cam.fy / TRUE_CAMERA.fy - 1),
            "cx_err_px": cam.cx - TRUE_CAMERA.cx, "cy_err_px": cam.cy - TRUE_CAMERA.cy,
            "k1": float(cam.D[0]), "k1_true": float(TRUE_CAMERA.D[0]),
            # the calibration's own 1-sigma of fx fy cx cy (px), from its report: what vps_node's
            # calibration_report parameter gives the covariance
            "std": read_intrinsics_std(out.with_name(f"{out.stem}_report.json"))}
    return cam, info


# ---- per-frame evaluation ---------------------------------------------------------------------------
@dataclass
class Rec:
    run: str
    t: float
    range_m: float
    visible: bool
    in_view: bool = False
    """The whole printed board is in the frame (SimFrame.in_view)."""
    ours_ok: bool = False
    ours_ms: float = 0.0
    ours_path: str = ""
    ours_cpu_ms: float = 0.0
    """This thread's CPU time for ours (the work; a core k times slower takes about k times it)."""
    ours_err_t: float = math.nan
    ours_err_v: float = math.nan
    nees_t: float = math.nan
    nees_v: float = math.nan
    reset_counter: int = 0
    base_ok: bool = False
    base_ms: float = 0.0
    base_err_t: float = math.nan
    base_err_v: float = math.nan
    tut_ok: bool = False
    tut_ms: float = 0.0
    tut_err_t: float = math.nan
    tut_err_v: float = math.nan
    timing: dict = field(default_factory=dict)
    """ours: the pipeline's per-stage ms (VpsResult.timing_ms, plus ``covariance`` from the profiling hook)."""
    est_range_m: float = math.nan
    extra: dict = field(default_factory=dict)


@contextlib.contextmanager
def covariance_timer():
    """Profiling hook: time ``rpa_vps.vps.pose.pose_covariance`` (called inside ``solve_pose``) while active;
    yields the list of ms per call."""
    inner = getattr(vps_pose, "pose_covariance", None)
    spent: list[float] = []
    if inner is None:
        yield spent
        return

    def timed(*a, **kw):
        t0 = time.perf_counter()
        try:
            return inner(*a, **kw)
        finally:
            spent.append((time.perf_counter() - t0) * 1e3)
    vps_pose.pose_covariance = timed
    try:
        yield spent
    finally:
        vps_pose.pose_covariance = inner


def chain_for(run: Run) -> FrameChain:
    if run.landing:  # board on the ground, face up, map = board frame; camera looking down
        return FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG))
    # thesis rig: a forward camera looking at the board standing upright (board frame rolled 90 deg)
    return FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_FORWARD_RPY_DEG),
                      pose_from_xyz_rpy_deg((0.0, 0.0, 1.5), (90.0, 0.0, 0.0)))


def evaluate(run: Run, sim: SimCamera, camera: CameraModel, progress: bool) -> list[Rec]:
    sim.trajectory = run.trajectory()
    chain = chain_for(run)
    pipe = VpsPipeline(BOARD, chain)
    times = run.frame_times()
    n = len(times)
    recs = []
    t_wall = time.monotonic()
    for k, t in enumerate(times):
        f = sim.frame(t)
        truth = f.T_target_in_cam
        r = Rec(run.name, t, float(np.linalg.norm(truth.apply(BOARD.center))), f.all_corners_visible, f.in_view)
        vtruth = chain.vehicle(truth)
        a = time.perf_counter()
        gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
        cpu0 = time.thread_time()
        with covariance_timer() as cov_ms:
            res = pipe.process(gray, camera, t)
        r.ours_ms = (time.perf_counter() - a) * 1e3
        r.ours_cpu_ms = (time.thread_time() - cpu0) * 1e3
        r.timing = dict(res.timing_ms, covariance=sum(cov_ms), to_gray=r.ours_ms - res.timing_ms["total"])
        r.ours_path, r.reset_counter = res.detector_path or "", res.reset_counter
        if res.detected:
            r.ours_ok = True
            e = pose_error(res.target_in_cam.R, res.target_in_cam.t, truth.R, truth.t)
            ev = pose_error(res.vehicle_in_map.R, res.vehicle_in_map.t, vtruth.R, vtruth.t)
            r.ours_err_t, r.ours_err_v = float(np.linalg.norm(e[:3])), float(np.linalg.norm(ev[:3]))
            r.nees_t, r.nees_v = nees(e, res.target_cov), nees(ev, res.vehicle_cov)
            r.est_range_m = float(np.linalg.norm(res.target_in_cam.apply(BOARD.center)))
        for who, baseline in BASELINES.items():
            a = time.perf_counter()
            gray_b = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
            b = baseline(gray_b, BOARD, camera)
            setattr(r, f"{who}_ms", (time.perf_counter() - a) * 1e3)
            if b is not None:
                setattr(r, f"{who}_ok", True)
                setattr(r, f"{who}_err_t", float(np.linalg.norm(b.t - truth.t)))
                setattr(r, f"{who}_err_v", float(np.linalg.norm(chain.vehicle(b).t - vtruth.t)))
        recs.append(r)
        if progress and (k % 60 == 0 or k == n - 1):
            print(f"  {run.name:11s} frame {k + 1:4d}/{n}  range {r.range_m:4.2f} m  "
                  f"ours {'ok' if r.ours_ok else '--'} {r.ours_ms:5.1f} ms  "
                  f"thesis {'ok' if r.base_ok else '--'} {r.base_ms:6.1f} ms  "
                  f"tutorial {'ok' if r.tut_ok else '--'} {r.tut_ms:6.1f} ms  "
                  f"({time.monotonic() - t_wall:.0f} s)", flush=True)
    return recs


# ---- real-time replay, statistics ----------------------------------------------------------------------
def replay(proc_ms: list[float], ok: list[bool], fps: float = FPS) -> tuple[np.ndarray, list[float]]:
    """Newest-frame policy at ``fps``: which frames get processed, and when each accepted pose is out.

    Frame k arrives at k / fps. A free worker takes the newest frame that has arrived; frames
    that arrived while it was busy, except the newest, are dropped.
    """
    n = len(proc_ms)
    processed = np.zeros(n, bool)
    out_times: list[float] = []
    free_at = 0.0
    k = 0
    while k < n:
        if free_at > k / fps:  # busy when frame k arrived: take the newest one at free_at
            k = min(n - 1, math.floor(free_at * fps + 1e-9))
        start = max(k / fps, free_at)
        free_at = start + proc_ms[k] / 1e3
        processed[k] = True
        if ok[k]:
            out_times.append(free_at)
        k += 1
    return processed, out_times


def rate_stats(out_times: list[float]) -> dict:
    if len(out_times) < 2:
        return {"min_hz": 0.0, "mean_hz": 0.0, "max_hz": 0.0}
    d = np.diff(out_times)
    d = d[d > 0]
    return {"min_hz": float(1 / d.max()), "mean_hz": float(1 / d.mean()), "max_hz": float(1 / d.min())}


def bin_table(recs: list[Rec]) -> list[dict]:
    rows = []
    for c in BINS_M:
        sel = [r for r in recs if r.visible and abs(r.range_m - c) < 0.25 and r.run != "absent"]
        if not sel:
            continue
        row = {"bin_m": float(c), "frames": len(sel)}
        for who in WHO:
            ok = [r for r in sel if getattr(r, f"{who}_ok")]
            row[f"{who}_det_pct"] = 100.0 * len(ok) / len(sel)
            for out in ("t", "v"):
                e = np.array([getattr(r, f"{who}_err_{out}") for r in ok])
                rng = np.array([r.range_m for r in ok])
                row[f"{who}_{out}_mean_cm"] = float(100 * e.mean()) if e.size else math.nan
                row[f"{who}_{out}_median_cm"] = float(100 * np.median(e)) if e.size else math.nan
                row[f"{who}_{out}_max_cm"] = float(100 * e.max()) if e.size else math.nan
                row[f"{who}_{out}_pct"] = float(100 * np.mean(e / rng)) if e.size else math.nan
                row[f"{who}_{out}_median_pct"] = float(100 * np.median(e / rng)) if e.size else math.nan
        row["per_run_t_median_pct"] = {}  # run: (frames both found, ours, tutorial) median target error % of range
        for run in dict.fromkeys(r.run for r in sel):
            both = [r for r in sel if r.run == run and r.ours_ok and r.tut_ok]
            if both:
                row["per_run_t_median_pct"][run] = (
                    len(both), float(100 * np.median([r.ours_err_t / r.range_m for r in both])),
                    float(100 * np.median([r.tut_err_t / r.range_m for r in both])))
        both = [r for r in sel if r.ours_ok and r.tut_ok]  # like for like: the frames both found
        row["common_frames_tut"] = len(both)
        row["ratio_t_ours_tut_common"] = float(np.median([r.ours_err_t / r.range_m for r in both])
                                               / np.median([r.tut_err_t / r.range_m for r in both])) \
            if both else math.nan
        for who in ("base", "tut"):  # ours / baseline, medians: < 1 means ours is better
            for out in ("t", "v"):
                row[f"ratio_{out}_ours_{who}"] = row[f"ours_{out}_median_cm"] / row[f"{who}_{out}_median_cm"] \
                    if row[f"{who}_{out}_median_cm"] > 0 else math.nan
        rows.append(row)
    return rows


def summary(recs: list[Rec]) -> dict:
    out: dict = {}
    present = [r for r in recs if r.visible]
    absent = [r for r in recs if r.run == "absent"]
    for who in WHO:
        ms_p = np.array([getattr(r, f"{who}_ms") for r in present])
        ms_a = np.array([getattr(r, f"{who}_ms") for r in absent])
        processed_all, rates = [], []
        for run in dict.fromkeys(r.run for r in recs):
            rr = [r for r in recs if r.run == run]
            processed, times = replay([getattr(r, f"{who}_ms") for r in rr], [getattr(r, f"{who}_ok") for r in rr])
            processed_all.append(processed)
            if run != "absent":
                rates.append(rate_stats(times))
        processed = np.concatenate(processed_all)
        out[who] = {
            "latency_present_median_ms": float(np.median(ms_p)),
            "latency_present_p95_ms": float(np.percentile(ms_p, 95)),
            "latency_absent_median_ms": float(np.median(ms_a)) if ms_a.size else math.nan,
            "latency_absent_p95_ms": float(np.percentile(ms_a, 95)) if ms_a.size else math.nan,
            "frames_processed_pct": float(100 * processed.mean()),
            "update_min_hz": float(min(r["min_hz"] for r in rates)),
            "update_mean_hz": float(np.mean([r["mean_hz"] for r in rates])),
            "update_max_hz": float(max(r["max_hz"] for r in rates)),
        }
        sel = [r for r in present if 0.25 <= r.range_m < 2.75 and r.run != "absent"]
        ok = [r for r in sel if getattr(r, f"{who}_ok")]
        out[who]["det_pct_0.5_2.5m"] = 100.0 * len(ok) / max(len(sel), 1)
        e = np.array([getattr(r, f"{who}_err_t") / r.range_m for r in ok])
        out[who]["target_err_pct_0.5_2.5m"] = float(100 * e.mean()) if e.size else math.nan
        out[who]["target_err_median_pct_0.5_2.5m"] = float(100 * np.median(e)) if e.size else math.nan
        evv = np.array([getattr(r, f"{who}_err_v") / r.range_m for r in ok])
        out[who]["vehicle_err_median_pct_0.5_2.5m"] = float(100 * np.median(evv)) if evv.size else math.nan
        ev = np.array([getattr(r, f"{who}_err_t") for r in ok])
        out[who]["target_err_mean_cm_0.5_2.5m"] = float(100 * ev.mean()) if ev.size else math.nan
    nt = np.array([r.nees_t for r in recs if r.ours_ok])
    nv = np.array([r.nees_v for r in recs if r.ours_ok])
    out["ours"].update({"nees_target_mean": float(nt.mean()), "nees_target_median": float(np.median(nt)),
                        "nees_vehicle_mean": float(nv.mean()), "nees_vehicle_median": float(np.median(nv)),
                        "nees_target_ratio": float(nt.mean() / 6), "nees_vehicle_ratio": float(nv.mean() / 6)})
    per_run = {}
    for run in dict.fromkeys(r.run for r in recs):
        rr = [r for r in recs if r.run == run]
        vis = [r for r in rr if r.visible]
        per_run[run] = {
            "frames": len(rr), "visible": len(vis),
            "ours_det_pct": 100 * sum(r.ours_ok for r in vis) / max(len(vis), 1),
            "base_det_pct": 100 * sum(r.base_ok for r in vis) / max(len(vis), 1),
            "tut_det_pct": 100 * sum(r.tut_ok for r in vis) / max(len(vis), 1),
            "ours_t_mean_cm": _mean_cm([r.ours_err_t for r in rr if r.ours_ok]),
            "ours_v_mean_cm": _mean_cm([r.ours_err_v for r in rr if r.ours_ok]),
            "base_t_mean_cm": _mean_cm([r.base_err_t for r in rr if r.base_ok]),
            "base_v_mean_cm": _mean_cm([r.base_err_v for r in rr if r.base_ok]),
            "tut_t_mean_cm": _mean_cm([r.tut_err_t for r in rr if r.tut_ok]),
            "tut_v_mean_cm": _mean_cm([r.tut_err_v for r in rr if r.tut_ok]),
            "ours_resets": int(rr[-1].reset_counter) if rr else 0,
            "ours_nees_t": _mean([r.nees_t for r in rr if r.ours_ok]),
            "paths": {p: sum(r.ours_path == p for r in rr) for p in ("roi", "guided", "downscaled", "full", "")},
        }
    out["runs"] = per_run
    return out


def _mean(v: list[float]) -> float:
    return float(np.mean(v)) if v else math.nan


def _mean_cm(v: list[float]) -> float:
    return float(100 * np.mean(v)) if v else math.nan


def _f(x: float, fmt: str = "5.1f") -> str:
    return format(x, fmt) if isinstance(x, (int, float)) and math.isfinite(x) else "  -  "


def print_tables(rows: list[dict], s: dict, calib: dict) -> None:
    print(f"\ncamera_info from calibrate_camera ({calib['views']} rendered views): fx {calib['fx_err_pct']:+.2f} %, "
          f"fy {calib['fy_err_pct']:+.2f} %, cx {calib['cx_err_px']:+.2f} px, cy {calib['cy_err_px']:+.2f} px, "
          f"k1 {calib['k1']:.4f} (true {calib['k1_true']:.4f}); all three pipelines use it")
    print("\nPer 50 cm range bin (Table 6.8 analogue), same frames for all: ours, thesis = the thesis pipeline (weak "
          "baseline),\ntutorial = plain OpenCV the tutorial's way (strong baseline). Errors: MEDIAN 3-D position "
          "error; ratio = ours / baseline (< 1: ours better)")
    print("        |        |    detected %     | target in camera: median % of range (max cm) | ratio ours/  |"
          " vehicle in map: median cm    | ratio ours/  | thesis")
    print("  bin m | frames | ours thesis tutor |    ours     |    thesis     |   tutorial    | thesis tutor |"
          "  ours   thesis  tutorial  | thesis tutor | T6.8 %")
    for r in rows:
        print(f"  {r['bin_m']:4.1f}  | {r['frames']:6d} | {_f(r['ours_det_pct'], '4.0f')} "
              f"{_f(r['base_det_pct'], '5.0f')}  {_f(r['tut_det_pct'], '5.0f')} | "
              f"{_f(r['ours_t_median_pct'], '5.3f')} ({_f(r['ours_t_max_cm'], '4.1f')}) | "
              f"{_f(r['base_t_median_pct'], '6.3f')} ({_f(r['base_t_max_cm'], '5.1f')}) | "
              f"{_f(r['tut_t_median_pct'], '6.3f')} ({_f(r['tut_t_max_cm'], '5.1f')}) | "
              f"{_f(r['ratio_t_ours_base'], '5.2f')}  {_f(r['ratio_t_ours_tut'], '5.2f')} | "
              f"{_f(r['ours_v_median_cm'], '6.2f')} {_f(r['base_v_median_cm'], '7.2f')} "
              f"{_f(r['tut_v_median_cm'], '8.2f')}   | {_f(r['ratio_v_ours_base'], '5.2f')}  "
              f"{_f(r['ratio_v_ours_tut'], '5.2f')} | "
              f"{_f(THESIS_TABLE_6_8.get(float(r['bin_m']), math.nan), '4.0f')}")
    worse = [r["bin_m"] for r in rows if not r["ratio_t_ours_tut_common"] < 1.0]
    print("  target error ratio ours / tutorial on the frames both found: "
          + ", ".join(f"{r['bin_m']:.1f} m {r['ratio_t_ours_tut_common']:.2f}" for r in rows))
    print(f"  target error: ours beats the strong baseline (frames both found) in {len(rows) - len(worse)} of "
          f"{len(rows)} bins"
          + (f"; not at {', '.join(f'{b:.1f}' for b in worse)} m (see NOTES below)" if worse else ""))
    for r in rows:
        if r["bin_m"] in worse:
            runs = ", ".join(f"{run} {a:.3f}/{b:.3f} ({n})" for run, (n, a, b) in r["per_run_t_median_pct"].items())
            print(f"    {r['bin_m']:.1f} m by run, median % ours/tutorial (frames): {runs}")
    o, b, u = s["ours"], s["base"], s["tut"]
    print("\nOver the run (30 fps stream, newest-frame policy)       ours          thesis        tutorial   target")

    def rate(x: dict) -> str:
        return f"{x['update_min_hz']:.0f}/{x['update_mean_hz']:.1f}/{x['update_max_hz']:.0f}"

    def lat(x: dict, k: str) -> str:
        return f"{x[f'latency_{k}_median_ms']:.1f} / {x[f'latency_{k}_p95_ms']:.1f}"
    lines = [
        ("update rate min / mean / max (Hz)", rate(o), rate(b), rate(u), "thesis 1/12/42"),
        ("frames processed (%)", *(f"{x['frames_processed_pct']:.1f}" for x in (o, b, u)), "100"),
        ("latency, board present: median / p95 (ms)", *(lat(x, "present") for x in (o, b, u)), "median <= 5"),
        ("latency, board absent: median / p95 (ms)", *(lat(x, "absent") for x in (o, b, u)), "median <= 5"),
        ("detected 0.5-2.5 m (%)", *(f"{x['det_pct_0.5_2.5m']:.1f}" for x in (o, b, u)), ">= 99"),
        ("target error 0.5-2.5 m, median (% of range)",
         *(f"{x['target_err_median_pct_0.5_2.5m']:.3f}" for x in (o, b, u)), "<= 1"),
        ("target error 0.5-2.5 m, mean (% of range)", *(f"{x['target_err_pct_0.5_2.5m']:.3f}" for x in (o, b, u)),
         "<= 1"),
        ("target error 0.5-2.5 m (mean cm)", *(f"{x['target_err_mean_cm_0.5_2.5m']:.2f}" for x in (o, b, u)),
         "thesis 18"),
        ("vehicle error 0.5-2.5 m, median (% of range)",
         *(f"{x['vehicle_err_median_pct_0.5_2.5m']:.3f}" for x in (o, b, u)), "<= 1"),
        ("NEES mean / 6: target, vehicle", f"{o['nees_target_ratio']:.2f}, {o['nees_vehicle_ratio']:.2f}", "n/a",
         "n/a", "0.5 - 2"),
    ]
    for name, a, c, d, tgt in lines:
        print(f"  {name:46s} {a:>13s} {c:>15s} {d:>15s}   {tgt}")
    print("  ratios ours / baseline (medians): target error "
          f"{o['target_err_median_pct_0.5_2.5m'] / b['target_err_median_pct_0.5_2.5m']:.2f} (thesis), "
          f"{o['target_err_median_pct_0.5_2.5m'] / u['target_err_median_pct_0.5_2.5m']:.2f} (tutorial); "
          f"vehicle error {o['vehicle_err_median_pct_0.5_2.5m'] / b['vehicle_err_median_pct_0.5_2.5m']:.2f}, "
          f"{o['vehicle_err_median_pct_0.5_2.5m'] / u['vehicle_err_median_pct_0.5_2.5m']:.2f}; latency present "
          f"{o['latency_present_median_ms'] / b['latency_present_median_ms']:.2f}, "
          f"{o['latency_present_median_ms'] / u['latency_present_median_ms']:.2f}")
    print("\nPer run        frames  detected % ours/thesis/tutorial  target mean cm ours/thesis/tutorial  "
          "vehicle mean cm ours/thesis/tutorial  resets  NEES/6")
    for name, r in s["runs"].items():
        print(f"  {name:12s} {r['frames']:5d}   {_f(r['ours_det_pct'])} / {_f(r['base_det_pct'])} / "
              f"{_f(r['tut_det_pct'])}         {_f(r['ours_t_mean_cm'], '6.2f')} / {_f(r['base_t_mean_cm'], '6.2f')} / "
              f"{_f(r['tut_t_mean_cm'], '6.2f')}         {_f(r['ours_v_mean_cm'], '6.2f')} / "
              f"{_f(r['base_v_mean_cm'], '6.2f')} / {_f(r['tut_v_mean_cm'], '6.2f')}        {r['ours_resets']:5d}   "
              f"{_f(r['ours_nees_t'] / 6, '5.2f')}")
    print("\nNOTES")
    for note in NOTES:
        print(f"  - {note}")
    print("  - shared, noisy 2-core machine: timings vary run to run; errors are deterministic for a seed")


def path_latency(recs: list[Rec]) -> dict:
    """Per motion run and detector path: frames, share, p50/p95 ms of the whole frame and of each stage."""
    out: dict = {}
    for run in MOTION_RUNS:
        rr = [r for r in recs if r.run == run]
        if not rr:
            continue
        ms = np.array([r.ours_ms for r in rr])
        d: dict = {"frames": len(rr), "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                   "max_ms": float(ms.max()), "goal_p95_ms": LATENCY_GOAL_P95_MS,
                   "detected_pct": 100.0 * np.mean([r.ours_ok for r in rr]),
                   "tut_detected_pct": 100.0 * np.mean([r.tut_ok for r in rr]),
                   "tut_p50_ms": float(np.median([r.tut_ms for r in rr])),
                   "tut_p95_ms": float(np.percentile([r.tut_ms for r in rr], 95)), "paths": {}}
        for path in ("roi", "guided", "downscaled", ""):
            sel = [r for r in rr if r.ours_path == path]
            if not sel:
                continue
            m = np.array([r.ours_ms for r in sel])
            stages = {k: (float(np.median(v)), float(np.percentile(v, 95)))
                      for k in STAGES if (v := [r.timing[k] for r in sel if k in r.timing])}
            d["paths"][path or "none"] = {"frames": len(sel), "share_pct": 100.0 * len(sel) / len(rr),
                                          "p50_ms": float(np.median(m)), "p95_ms": float(np.percentile(m, 95)),
                                          "stages_p50_p95_ms": stages}
        out[run] = d
    return out


SLOW_CORE = 4.0
"""A Pi 4 core is 3-4x slower than this x86 core: the latency it would see is this times our CPU time."""


def full_view_detection(recs: list[Rec], runs: list[str]) -> dict:
    """Per run: frames with the whole board in view at 0.3-4 m, the share of them with a pose (ours, thesis,
    tutorial), ours' wall and CPU ms p50 / p95 and the p95 a core SLOW_CORE times slower would see."""
    out = {}
    for run in runs:
        rr = [r for r in recs if r.run == run]
        sel = [r for r in rr if r.in_view and 0.3 <= r.range_m <= 4.0]
        if not sel:
            continue
        cpu = np.array([r.ours_cpu_ms for r in rr])
        ms = np.array([r.ours_ms for r in rr])
        posed = [r.t for r in rr if r.ours_ok]
        out[run] = {"frames": len(rr), "in_view": len(sel),
                    **{f"{who}_det_pct": 100.0 * np.mean([getattr(r, f"{who}_ok") for r in sel]) for who in WHO},
                    "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
                    "cpu_p50_ms": float(np.median(cpu)), "cpu_p95_ms": float(np.percentile(cpu, 95)),
                    "slow_core_p50_ms": SLOW_CORE * float(np.median(cpu)),
                    "slow_core_p95_ms": SLOW_CORE * float(np.percentile(cpu, 95)),
                    "tut_p50_ms": float(np.median([r.tut_ms for r in rr])),
                    "tut_p95_ms": float(np.percentile([r.tut_ms for r in rr], 95)),
                    "max_pose_gap_s": float(np.diff(posed).max()) if len(posed) > 1 else math.nan}
    return out


def print_full_view(fv: dict) -> None:
    print("\nBoards in full view at 0.3-4 m (issue 21 item 1: goal >= 99 % with a pose, smooth or not); ours' "
          f"CPU time and what a {SLOW_CORE:.0f}x slower core (a Pi 4) would take")
    print("  run              frames in view | detected % ours / thesis / tutorial | ours ms p50 / p95 / max | "
          f"CPU p50 / p95 | {SLOW_CORE:.0f}x core p50 / p95 | tutorial p50 / p95")
    for run, d in fv.items():
        print(f"  {run:16s} {d['frames']:6d} {d['in_view']:7d} |   {d['ours_det_pct']:5.1f} / "
              f"{d['base_det_pct']:5.1f} / {d['tut_det_pct']:5.1f}           | {d['p50_ms']:5.1f} / "
              f"{d['p95_ms']:5.1f} / {d['max_ms']:5.1f}   | "
              f"{d['cpu_p50_ms']:5.1f} / {d['cpu_p95_ms']:5.1f} |  {d['slow_core_p50_ms']:6.1f} / "
              f"{d['slow_core_p95_ms']:6.1f}     | {d['tut_p50_ms']:5.1f} / {d['tut_p95_ms']:5.1f}")


def print_path_latency(pl: dict) -> None:
    print(f"\nLatency under motion, per detector path (ours; goal p95 <= {LATENCY_GOAL_P95_MS:.0f} ms per 720p frame; "
          "'none': no board found)")
    for run, d in pl.items():
        print(f"  {run}: {d['frames']} frames, p50 {d['p50_ms']:.1f} ms, p95 {d['p95_ms']:.1f} ms, max "
              f"{d['max_ms']:.1f} ms, detected {d['detected_pct']:.1f} %   (OpenCV tutorial: p50 {d['tut_p50_ms']:.1f}"
              f" / p95 {d['tut_p95_ms']:.1f} ms, detected {d['tut_detected_pct']:.1f} %)")
        print("    path        frames  share % |  p50 / p95 ms | per stage p50 / p95 ms")
        for path, q in d["paths"].items():
            st = "  ".join(f"{k} {a:.1f}/{b:.1f}" for k, (a, b) in q["stages_p50_p95_ms"].items() if k != "total")
            print(f"    {path:10s} {q['frames']:6d}  {q['share_pct']:6.1f}  | {q['p50_ms']:5.1f} / {q['p95_ms']:5.1f} "
                  f"| {st}")


def plot(recs: list[Rec], rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(13, 8.5))
    a = ax[0, 0]
    xr = [r for r in recs if r.run == "x_approach"]
    t = [r.t for r in xr]
    a.plot(t, [r.range_m for r in xr], "k-", lw=1, label="true range")
    a.plot([r.t for r in xr if r.ours_ok], [r.est_range_m for r in xr if r.ours_ok], "b.", ms=2, label="ours")
    a.set(title="X approach 0.5 -> 4 m: range to the board", xlabel="t (s)", ylabel="m")
    a2 = a.twinx()
    a2.semilogy([r.t for r in xr if r.ours_ok], [100 * r.ours_err_t for r in xr if r.ours_ok], "b-", lw=0.6, alpha=0.5)
    a2.semilogy([r.t for r in xr if r.base_ok], [100 * r.base_err_t for r in xr if r.base_ok], "r-", lw=0.6, alpha=0.5)
    a2.semilogy([r.t for r in xr if r.tut_ok], [100 * r.tut_err_t for r in xr if r.tut_ok], "g-", lw=0.6, alpha=0.5)
    a2.set_ylabel("3-D error (cm): ours blue, thesis red, tutorial green")
    a.legend(loc="upper left")
    a = ax[0, 1]
    c = [r["bin_m"] for r in rows]
    w = 0.12
    a.bar(np.array(c) - 1.5 * w, [r["ours_t_median_pct"] for r in rows], w, label="ours, target in camera")
    a.bar(np.array(c) - 0.5 * w, [r["ours_v_median_pct"] for r in rows], w, label="ours, vehicle in map")
    a.bar(np.array(c) + 0.5 * w, [r["base_t_median_pct"] for r in rows], w, label="thesis pipeline, target")
    a.bar(np.array(c) + 1.5 * w, [r["tut_t_median_pct"] for r in rows], w, label="OpenCV tutorial, target")
    a.plot(list(THESIS_TABLE_6_8), list(THESIS_TABLE_6_8.values()), "ks--", label="thesis Table 6.8 (real rig)")
    a.set_yscale("log")
    a.set(title="median 3-D error, % of range, per 50 cm bin", xlabel="range (m)", ylabel="%")
    a.legend(fontsize=8)
    a = ax[1, 0]
    for run, col in zip(("y_sweep", "z_sweep", "free_3d", "landing"), "gmcy", strict=True):
        rr = [r for r in recs if r.run == run and r.ours_ok]
        a.semilogy([r.range_m for r in rr], [100 * r.ours_err_v for r in rr], ".", color=col, ms=2,
                   label=f"{run} vehicle (ours)")
    rr = [r for r in recs if r.ours_ok]
    a.semilogy([r.range_m for r in rr], [100 * r.ours_err_t for r in rr], "b.", ms=1, alpha=0.4, label="target (ours)")
    rb = [r for r in recs if r.base_ok]
    a.semilogy([r.range_m for r in rb], [100 * r.base_err_t for r in rb], "r.", ms=1, alpha=0.4,
               label="target (thesis)")
    rb = [r for r in recs if r.tut_ok]
    a.semilogy([r.range_m for r in rb], [100 * r.tut_err_t for r in rb], "g.", ms=1, alpha=0.4,
               label="target (tutorial)")
    a.set(title="3-D error vs range, all runs", xlabel="range (m)", ylabel="cm")
    a.legend(fontsize=7, markerscale=4)
    a = ax[1, 1]
    for who, col in (("ours", "b"), ("base", "r"), ("tut", "g")):
        ms = np.array([getattr(r, f"{who}_ms") for r in recs])
        a.hist(np.clip(ms, 0.1, 1000), bins=np.logspace(-1, 3, 60), histtype="step", color=col,
               label=LABEL[who])
    a.axvline(1000 / FPS, color="k", ls=":", label="30 fps frame period")
    a.set_xscale("log")
    a.set(title="per-frame processing time", xlabel="ms", ylabel="frames")
    a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- adversarial frames (bounded search cost) --------------------------------------------------------
ADVERSARIAL_GOAL_MS = 100.0


def _baseline_child(res: str, kind: str) -> None:
    """Child process: the plain OpenCV search on one adversarial frame; prints its ms."""
    from rpa_vps.vps import adversarial
    cv2.setNumThreads(1)
    w, h = adversarial.RESOLUTIONS[res]
    img = dict(adversarial.frames(w, h))[kind]
    t0 = time.perf_counter()
    cv2.findChessboardCorners(img, BOARD.pattern_size)
    print((time.perf_counter() - t0) * 1e3, flush=True)


def adversarial_latency(timeout_s: float, reps: int, progress: bool) -> dict:
    from rpa_vps.vps import adversarial
    out: dict = {"goal_ms": ADVERSARIAL_GOAL_MS, "baseline_timeout_s": timeout_s, "resolutions": {}}
    photos = adversarial.photo_sets()
    for res, (w, h) in adversarial.RESOLUTIONS.items():
        cam = CameraModel.from_fov(w, h, 70.0)
        ours, base, frames = [], [], {}
        for kind, img in adversarial.frames(w, h, photos):
            ms = []
            for _ in range(reps):
                pipe = VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (0, 0, 0))))
                t0 = time.perf_counter()
                r = pipe.process(img, cam, 0.0)
                ms.append((time.perf_counter() - t0) * 1e3)
            try:
                p = subprocess.run([sys.executable, __file__, "--baseline-frame", res, kind], capture_output=True,
                                   text=True, timeout=timeout_s)
                b = float(p.stdout.strip().splitlines()[-1])
            except (subprocess.TimeoutExpired, ValueError, IndexError):
                b = math.inf  # still searching when stopped
            ours.append(max(ms))
            base.append(b)
            frames[kind] = {"ours_max_ms": max(ms), "ours_detected": bool(r.detected), "baseline_ms": b}
            if progress:
                print(f"  {res:5s} {kind:24s} ours {max(ms):6.1f} ms   baseline "
                      f"{b:8.1f} ms" if math.isfinite(b) else f"  {res:5s} {kind:24s} ours {max(ms):6.1f} ms   "
                      f"baseline > {timeout_s * 1e3:.0f} ms (stopped)", flush=True)
        gap = interleaved_pose_gap(cam, frames_list := list(adversarial.frames(w, h, photos)))
        o, b = np.array(ours), np.array(base)
        out["resolutions"][res] = {
            "pose_gap_max_ms": gap["max_gap_ms"], "pose_gap_board_frames": gap["board_frames"],
            "pose_gap_poses": gap["poses"], "interleaved_adversarial_frames": len(frames_list),
            "frames": len(ours), "ours_max_ms": float(o.max()), "ours_p95_ms": float(np.percentile(o, 95)),
            "ours_over_goal": int((o > ADVERSARIAL_GOAL_MS).sum()),
            "ours_false_detections": sum(f["ours_detected"] for f in frames.values()),
            "baseline_max_ms": float(b.max()), "baseline_p95_ms": float(np.percentile(b, 95)),
            "baseline_stopped": int(np.isinf(b).sum()), "per_frame": frames}
    return out


def interleaved_pose_gap(cam: CameraModel, adv: list) -> dict:
    """A board frame, an adversarial frame, a board frame, ... through ONE pipeline (tracking on),
    processed back to back: the longest wall time between two poses (goal: <= 200 ms)."""
    sim = SimCamera(cam, BOARD, effects=Effects(noise_sigma_dn=1.0, seed=4), supersampling=1)
    pipe = VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (0, 0, 0))))
    t, last, max_gap, poses, boards = 0.0, None, 0.0, 0, 0
    for k, (_kind, img) in enumerate(adv):
        for frame in ("board", "adversarial"):
            t += 1 / FPS
            if frame == "board":
                R = so3_exp([0.1 + 0.005 * k, -0.1, 0.01 * k])
                truth = Pose(R, np.array([0.005 * k, 0.0, 1.0]) - R @ BOARD.center)
                g = cv2.cvtColor(sim.frame_at_pose(truth, t).image, cv2.COLOR_BGR2GRAY)
                boards += 1
            else:
                g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            r = pipe.process(g, cam, t)
            now = time.perf_counter()
            if frame == "board" and r.detected:
                poses += 1
                if last is not None:
                    max_gap = max(max_gap, (now - last) * 1e3)
                last = now
    return {"max_gap_ms": max_gap, "poses": poses, "board_frames": boards}


def print_adversarial(a: dict) -> None:
    t = a["baseline_timeout_s"] * 1e3
    print(f"\nAdversarial frames, no board (fresh pipeline per frame; goal: every frame <= {a['goal_ms']:.0f} ms)")
    print("  res   | frames |  ours max / p95 ms | over goal | false det |  plain OpenCV max / p95 ms (stopped)")

    def f(x: float) -> str:
        return f"{x:8.1f}" if math.isfinite(x) else f"> {t:6.0f}"
    for res, r in a["resolutions"].items():
        print(f"  {res:5s} | {r['frames']:6d} | {r['ours_max_ms']:7.1f} / {r['ours_p95_ms']:6.1f}  | "
              f"{r['ours_over_goal']:9d} | {r['ours_false_detections']:9d} | "
              f"{f(r['baseline_max_ms'])} / {f(r['baseline_p95_ms'])} ({r['baseline_stopped']})")
    print("  board and adversarial frames alternating through one pipeline (goal: no gap between poses > 200 ms)")
    for res, r in a["resolutions"].items():
        print(f"  {res:5s} | poses on {r['pose_gap_poses']}/{r['pose_gap_board_frames']} board frames, "
              f"longest gap between poses {r['pose_gap_max_ms']:.1f} ms")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_vps", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="runs 3x faster, 15 calibration views")
    p.add_argument("--out", type=Path, default=ROOT / "bench_results")
    p.add_argument("--adversarial-timeout-s", type=float, default=None,
                   help="stop the plain OpenCV search on an adversarial frame after this long (default 2, quick 1)")
    p.add_argument("--adversarial-only", action="store_true", help="only the adversarial-frame latency case")
    p.add_argument("--no-adversarial", action="store_true", help="skip the adversarial-frame latency case")
    p.add_argument("--runs", default="", help="only the runs whose names match these comma-separated patterns "
                   "(fnmatch; non-smooth ones are ns_*)")
    p.add_argument("--baseline-frame", nargs=2, metavar=("RES", "KIND"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    if args.baseline_frame:
        _baseline_child(*args.baseline_frame)
        return 0
    timeout_s = args.adversarial_timeout_s or (1.0 if args.quick else 2.0)
    if args.adversarial_only:
        args.out.mkdir(parents=True, exist_ok=True)
        print("adversarial frames ...", flush=True)
        a = adversarial_latency(timeout_s, 1 if args.quick else 3, progress=True)
        print_adversarial(a)
        (args.out / "vps_adversarial.json").write_text(json.dumps(a, indent=1, default=float))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench_vps_") as tmp:
        print("calibrating with calibrate_camera on a rendered set ...", flush=True)
        camera, calib = calibrate(15 if args.quick else 25, Path(tmp))
    print(f"  done in {calib['seconds']} s: fx {camera.fx:.2f} (true {TRUE_CAMERA.fx:.2f}), "
          f"D {np.round(camera.D, 4).tolist()}", flush=True)
    sim = SimCamera(TRUE_CAMERA, BOARD, effects=Effects(**STREAM, exposure_s=1 / 60, seed=1), supersampling=2,
                    background=Background("noise", seed=3))
    recs: list[Rec] = []
    ns_recs: list[Rec] = []
    for run in make_runs(3.0 if args.quick else 1.0) + nonsmooth_runs(args.quick):
        if args.runs and not any(fnmatch.fnmatch(run.name, pat) for pat in args.runs.split(",")):
            continue
        print(f"run {run.name} ({len(run.frame_times())} frames over {run.duration_s:.1f} s)", flush=True)
        (ns_recs if run.times_s is not None else recs).extend(evaluate(run, sim, camera, progress=True))
    adv = None
    if not args.no_adversarial:
        print("adversarial frames ...", flush=True)
        adv = adversarial_latency(timeout_s, 1 if args.quick else 3, progress=True)
    fv = full_view_detection(recs + ns_recs, list(dict.fromkeys(r.run for r in recs + ns_recs)))
    rows = bin_table(recs) if recs else []
    s = summary(recs) if recs else {}
    pl = path_latency(recs)
    if recs:
        print_tables(rows, s, calib)
    print_path_latency(pl)
    print_full_view(fv)
    if adv is not None:
        print_adversarial(adv)
    result = {"bench": "vps", "quick": args.quick, "fps": FPS, "frames": len(recs),
              "camera_true": TRUE_CAMERA.to_dict(), "calibration": calib, "bins": rows, "summary": s,
              "thesis": {"table_6_8_pct": THESIS_TABLE_6_8, "mean_cm_table_6_9": 18, "update_hz": [1, 12, 42]},
              "adversarial": adv, "path_latency": pl, "full_view": fv, "wall_s": round(time.monotonic() - t0, 1),
              "note": "shared 2-core machine, timings noisy; errors deterministic for the seeds"}
    (args.out / "vps.json").write_text(json.dumps(result, indent=1, default=float))
    if any(r.run == "x_approach" for r in recs):
        plot(recs, rows, args.out / "vps.png")
    print(f"\nwrote {args.out / 'vps.json'} and {args.out / 'vps.png'} in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
