"""Synthetic camera renderer at 1280x720: frame time with supersampling 1/2/3 and each effect.

Camera: 1280x720, HFOV 70 deg, plumb_bob k1=-0.25 k2=0.05 (the camera_node sim default);
board 9x6 inner corners, 40 mm squares, 30 mm border. Scenes:
  hover  - the default trajectory: hovering where the board spans half the image width;
  circle - circling the board's axis at 0.3 x that distance (the camera moves: motion blur);
  full   - the board fills the whole frame (worst case: every pixel computed).

Baseline, measured in the same run: a straight numpy ray cast with 2x2 supersampling in
float32 (rays precomputed once; per frame: rotate every ray into the target frame, intersect
z = 0, evaluate the squares procedurally, background, 2x2 mean).

A frame is one SimCamera.frame(t) (render + effects + ground truth). Medians of N frames
along the trajectory at 30 fps spacing. "one core": os.sched_setaffinity({0}) and
cv2.setNumThreads(1), the camera node's budget (``--core N``, default the last core, as other
jobs tend to sit on cpu 0); "all cores": every core and OpenCV's threads. The baseline is
measured before and after the one-core cases; ratios use the faster of the two (conservative).
The machine is shared with other engineers' jobs on 2 cores: numbers are noisy; medians.
Prints a table and writes bench_results/renderer.json and renderer_frames.png (what each case
looks like). ``--quick``: fewer frames.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Background, Effects, SimCamera, circle, fronto_distance_m, hover
from rpa_sim.render.camera import REALTIME_HEADROOM

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "renderer.json"
W, H, FPS = 1280, 720, 30.0
CAM = CameraModel.from_fov(W, H, 70.0, D=(-0.25, 0.05, 0.0, 0.0, 0.0), camera_name="sim")
BOARD = ChessboardTarget(9, 6, 0.04, 0.03)
D_HOVER = fronto_distance_m(BOARD, CAM.hfov_deg, 0.5)


def scene(name: str):
    if name == "hover":
        return hover(BOARD, D_HOVER)
    if name == "circle":
        return circle(BOARD, 0.3 * D_HOVER, D_HOVER, 4.0)
    return Pose(t=BOARD.center - np.array([0.0, 0.0, fronto_distance_m(BOARD, CAM.hfov_deg, 1.3)]))


CASES = [  # (label, scene, supersampling, Effects kwargs, Renderer kwargs)
    ("ss=1", "hover", 1, {}, {}),
    ("ss=2 (default)", "hover", 2, {}, {}),
    ("ss=3", "hover", 3, {}, {}),
    ("ss=1", "full", 1, {}, {}),
    ("ss=2 (default)", "full", 2, {}, {}),
    ("ss=3", "full", 3, {}, {}),
    ("ss=2 (default)", "circle", 2, {}, {}),
    ("ss=2 + blur 1.0 px", "hover", 2, {"blur_sigma_px": 1.0}, {}),
    ("ss=2 + noise 3 DN", "hover", 2, {"noise_sigma_dn": 3.0, "seed": 1}, {}),
    ("ss=2 + JPEG q80", "hover", 2, {"jpeg_quality": 80}, {}),
    ("ss=2 + gain 1.3 / -10 DN", "hover", 2, {"gain": 1.3, "brightness_dn": -10.0}, {}),
    ("ss=2 + fixed motion 8 px", "hover", 2, {"motion_blur_px": 8.0, "motion_blur_angle_deg": 30.0}, {}),
    ("ss=2 + motion 10 ms kernel", "circle", 2, {"exposure_s": 0.010}, {}),
    ("ss=2 + motion 10 ms exact x8", "circle", 2, {"exposure_s": 0.010, "motion_blur": "exact"}, {}),
    ("ss=2 + noise background", "hover", 2, {}, {"background": Background("noise", seed=2)}),
    ("ss=2 + blur+noise+JPEG", "hover", 2, {"blur_sigma_px": 0.8, "noise_sigma_dn": 2.0, "jpeg_quality": 85}, {}),
    ("richest: ss=3 + all + exact x8", "circle", 3,
     {"blur_sigma_px": 0.8, "noise_sigma_dn": 2.0, "jpeg_quality": 85, "exposure_s": 0.010,
      "motion_blur": "exact", "gain": 1.1}, {"background": Background("noise", seed=2)}),
]


def numpy_raycast_setup(ss: int) -> np.ndarray:
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(W)[:, None] + off).reshape(-1)
    v = (np.arange(H)[:, None] + off).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    rays = CAM.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]))
    return np.column_stack([rays, np.ones(len(rays))]).astype(np.float32)


def numpy_raycast(rays: np.ndarray, pose: Pose, ss: int) -> np.ndarray:
    """Per frame, in float32: rays into the target frame, intersect z = 0, squares, 2x2 mean."""
    d = rays @ pose.R.astype(np.float32)  # ray directions in the target frame
    o = pose.inverse().t.astype(np.float32)
    lam = -o[2] / d[:, 2]
    x = o[0] + lam * d[:, 0]
    y = o[1] + lam * d[:, 1]
    sq = np.float32(BOARD.square_size_m)
    sx0, sx1, sy0, sy1 = BOARD.squares_extent_m
    ex0, ex1, ey0, ey1 = BOARD.extent_m
    black = ((np.floor(x / sq) + np.floor(y / sq)) % 2 == 0) & (x >= sx0) & (x < sx1) & (y >= sy0) & (y < sy1)
    board = (lam > 0) & (x >= ex0) & (x < ex1) & (y >= ey0) & (y < ey1)
    val = np.where(board, np.where(black, np.float32(25), np.float32(225)), np.float32(110))
    return val.reshape(H, ss, W, ss).mean(axis=(1, 3)).astype(np.uint8)


def stats(ts: list[float]) -> dict[str, float]:
    a = np.array(ts) * 1e3
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)), "n": len(ts)}


def bench_baseline(rays: np.ndarray, n: int) -> list[float]:
    traj = scene("hover")
    numpy_raycast(rays, traj.pose(0.0).inverse(), 2)
    ts = []
    for i in range(n):
        t0 = time.perf_counter()
        numpy_raycast(rays, traj.pose((i + 1) / FPS).inverse(), 2)
        ts.append(time.perf_counter() - t0)
    return ts


def bench_case(label: str, scn: str, ss: int, eff: dict, rkw: dict, n: int, sims: dict) -> dict:
    key = (scn, ss, json.dumps(eff, sort_keys=True), repr(rkw))
    if key not in sims:
        t0 = time.perf_counter()
        sims[key] = SimCamera(CAM, BOARD, scene(scn), Effects(**eff), supersampling=ss, **rkw)
        sims[key].build_s = time.perf_counter() - t0
    sim = sims[key]
    timing = sim.measure_render_time(n, fps=FPS)
    return {"label": label, "scene": scn, "supersampling": ss, "effects": eff,
            "background": rkw["background"].kind if "background" in rkw else "grey",
            "median_ms": timing.median_s * 1e3, "p90_ms": timing.p90_s * 1e3, "max_ms": timing.max_s * 1e3,
            "n": n, "realtime_30fps": timing.realtime_capable(FPS), "build_s": sim.build_s}


def contact_sheet(sims: dict, path: Path) -> None:
    """A PNG of what the cases look like: full frames, and 4x zooms on a corner of the board."""
    tiles = []
    for label, scn, ss, eff, rkw in CASES:
        key = (scn, ss, json.dumps(eff, sort_keys=True), repr(rkw))
        if key not in sims:
            continue
        f = sims[key].frame(0.5)
        img = f.image.copy()
        u, v = np.round(f.corners_px[0]).astype(int)
        zoom = cv2.resize(f.image[max(v - 20, 0):v + 20, max(u - 20, 0):u + 20], (160, 160),
                          interpolation=cv2.INTER_NEAREST)
        img = cv2.resize(img, (480, 270), interpolation=cv2.INTER_AREA)
        img[:160, -160:] = zoom
        cv2.putText(img, f"{label} [{scn}]", (6, 262), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1)
        tiles.append(img)
    while len(tiles) % 3:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + 3]) for i in range(0, len(tiles), 3)]
    cv2.imwrite(str(path), np.vstack(rows))


def use_cores(cpus: set[int]) -> None:
    """Run on ``cpus`` with as many OpenCV threads."""
    os.sched_setaffinity(0, cpus)
    cv2.setNumThreads(len(cpus))


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n = 8 if quick else 24
    all_cpus = set(os.sched_getaffinity(0))
    core = int(argv[argv.index("--core") + 1]) if "--core" in argv else max(all_cpus)
    print(f"renderer benchmark: {W}x{H}, k1=-0.25, board {BOARD.pattern_size} (hover at {D_HOVER:.2f} m), "
          f"{n} frames per case; shared noisy 2-core machine, medians", flush=True)
    results: dict = {"config": {"width": W, "height": H, "fps": FPS, "hfov_deg": CAM.hfov_deg,
                                "distortion": CAM.D.tolist(), "board": list(BOARD.pattern_size),
                                "hover_distance_m": D_HOVER, "frames_per_case": n,
                                "realtime_rule": f"p90 <= {REALTIME_HEADROOM} / fps", "one_core_cpu": core,
                                "machine": f"{os.cpu_count()} cores, shared with other jobs"}}
    one = {core}
    use_cores(one)
    print(f"baseline: straight numpy ray cast, 2x2 supersampling, one core (cpu {core}) ...", flush=True)
    rays = numpy_raycast_setup(2)
    before = bench_baseline(rays, max(4, n // 3))
    print(f"  {np.median(before) * 1e3:.1f} ms median (measured again after the one-core cases)", flush=True)
    sims: dict = {}
    for mode, cpus in (("one_core", one), ("all_cores", all_cpus)):
        use_cores(cpus)
        rows = []
        for label, scn, ss, eff, rkw in CASES:
            r = bench_case(label, scn, ss, eff, rkw, n, sims)
            rows.append(r)
            print(f"  [{mode}] {label:32s} {scn:6s} {r['median_ms']:7.1f} ms", flush=True)
        results[mode] = rows
        if cpus == one:
            after = bench_baseline(rays, max(4, n // 3))
            base = stats(before + after)
            base["median_before_ms"] = float(np.median(before) * 1e3)
            base["median_after_ms"] = float(np.median(after) * 1e3)
            # ratios against the faster of the two (the machine is shared): conservative
            base["reference_ms"] = min(base["median_before_ms"], base["median_after_ms"])
            results["baseline_numpy_raycast_ss2"] = base
    for rows in (results["one_core"], results["all_cores"]):
        for r in rows:
            r["speedup_vs_baseline"] = base["reference_ms"] / r["median_ms"]

    print()
    print(f"baseline (numpy ray cast, ss=2, one core): median {base['median_before_ms']:.0f} ms before and "
          f"{base['median_after_ms']:.0f} ms after the one-core cases; 'x base' = the faster of the two "
          f"({base['reference_ms']:.0f} ms) / case median")
    hdr = (f"{'case':32s} {'scene':6s} | {'1 core med':>10s} {'p90':>6s} {'x base':>6s} {'30fps':>5s} | "
           f"{'all med':>7s} {'p90':>6s}")
    print(hdr)
    print("-" * len(hdr))
    for a, b in zip(results["one_core"], results["all_cores"], strict=True):
        print(f"{a['label']:32s} {a['scene']:6s} | {a['median_ms']:8.1f}ms {a['p90_ms']:6.1f} "
              f"{a['speedup_vs_baseline']:6.1f} {'yes' if a['realtime_30fps'] else 'NO':>5s} | "
              f"{b['median_ms']:5.1f}ms {b['p90_ms']:6.1f}")
    builds = {}
    for (_, ss, _, _), sim in sims.items():
        builds.setdefault(ss, sim.build_s)
    results["build_s_by_supersampling"] = builds
    print("construction (per-sample rays, once per camera):",
          ", ".join(f"ss={k}: {v:.1f} s" for k, v in sorted(builds.items())))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2))
    png = OUT.with_name("renderer_frames.png")
    contact_sheet(sims, png)
    print(f"wrote {OUT.relative_to(ROOT)} and {png.relative_to(ROOT)} (frames, with a 4x zoom on a corner)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
