#!/usr/bin/env python3
"""bench_vps_aiding: attitude-aided vs unaided vehicle pose, and the covariance's honesty (NEES), per range bin.

Rig (as bench_vps): the sim camera at 1280 x 720, 70 deg HFOV (f = 900 px), k1 = -0.25; the thesis's
7 x 5 inner-corner board of 28 mm squares; blur 0.8 px, sensor noise 2.5 DN, JPEG 50; the camera_info
comes from OUR calibrate_camera on a rendered calibration set (bench_vps.calibrate), not the truth.

Two rigs, each face-on and oblique (the camera 35 deg off the board's normal, random azimuth), range
bins 0.5 .. 4 m (a bin spans +-0.25 m; poses drawn at random within it, camera roll about its axis
+-10 deg, a few degrees of aim jitter, a linear motion blur of 0-3 px in any direction):

- ``landing``: a camera looking down at a pad lying level (board_rpy_deg 0,0,0): the precision
  landing geometry. Gravity fixes both of the board's weakly observed tilts.
- ``thesis``: a forward camera at an upright board (board rolled 90 deg in map), as chapter 6. Here
  the face-on weak axes are the camera's pitch (fixed by gravity) and its yaw (about the vertical,
  which gravity cannot see), so aiding can only halve the problem.

Per frame, through the full chain (render -> VpsPipeline with our calibration -> base_link in map):
the unaided pose (the baseline, our pipeline as today) and the aided pose, with the attitude = the
true base_link attitude with 0.5 deg (1 sigma) roll and pitch noise, covariance (0.5 deg)^2. Vehicle
position error in % of range (mean and median) and NEES/6 (mean and median; honest = 1, goal 0.5-2).
"att. floor %" is the attitude noise itself as a position error (|tilt error| x range, in % of range):
with 0.5 deg per axis its mean is 1.25 x 0.5 deg = 1.09 % of range, the floor of any aided solve
once the image's own tilt information has faded (far, face-on).

``--calib-sigma fallback,own`` runs the covariance's calibration term both ways on the same frames: the fixed
``cov_focal_sigma_rel`` / ``cov_principal_sigma_px`` against the calibration's own 1-sigma (calibrate_camera's
report; zero for ``--true-camera``, an exact model); ``zero`` drops the term (a diagnostic).

Writes bench_results/vps_aiding.json and .png. ``--quick``: fewer frames per bin and calibration views.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from rpa_common.geometry import Pose, look_at
from rpa_common.rotations import quaternion_from_matrix, so3_exp
from tqdm import tqdm

from rpa_sim.render import Background, Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, nees, pose_error, pose_from_xyz_rpy_deg
from rpa_vps.vps.aiding import AidingState, Attitude
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, CAMERA_FORWARD_RPY_DEG
from rpa_vps.vps.pipeline import PipelineConfig
from rpa_vps.vps.pose import CovarianceModel

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_vps import BOARD, STREAM, TRUE_CAMERA, calibrate

ROOT = Path(__file__).resolve().parents[2]
BINS_M = np.arange(0.5, 4.01, 0.5)
ATT_SIGMA_DEG = 0.5
OBLIQUE_DEG = 35.0
GOAL_PCT = 1.0
MAX_BLUR_PX = 3.0


def chain_for(rig: str) -> FrameChain:
    if rig == "landing":
        return FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG))
    return FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_FORWARD_RPY_DEG),
                      pose_from_xyz_rpy_deg((0.0, 0.0, 1.5), (90.0, 0.0, 0.0)))


def camera_pose(rng: np.random.Generator, d: float, oblique: bool) -> Pose:
    """T_cam_in_target: the camera ``d`` from the board's centre, on the face side (target -z)."""
    c = BOARD.center
    if oblique:
        az = rng.uniform(0, 2 * math.pi)
        a = math.radians(OBLIQUE_DEG)
        direction = np.array([math.sin(a) * math.cos(az), math.sin(a) * math.sin(az), -math.cos(a)])
    else:
        direction = np.array([*rng.normal(0, 0.03, 2), -1.0])
        direction /= np.linalg.norm(direction)
    aim = c + np.array([*rng.normal(0, 0.02 * d, 2), 0.0])
    T = look_at(c + d * direction, aim, up=(0.0, -1.0, 0.0))
    return Pose(T.R @ so3_exp([0.0, 0.0, math.radians(rng.uniform(-10, 10))]), T.t)


def run(camera, n_per_bin: int, seed: int, progress: bool,
        configs: dict[str, PipelineConfig] | None = None) -> dict[str, list[dict]]:
    """The records per config label, every config on the same rendered frames."""
    configs = {"default": PipelineConfig()} if configs is None else configs
    sim = SimCamera(TRUE_CAMERA, BOARD, effects=Effects(**STREAM, seed=seed), supersampling=2,
                    background=Background("noise", seed=3))
    rng = np.random.default_rng(seed)
    recs: dict[str, list[dict]] = {label: [] for label in configs}
    cases = [(rig, geo, c) for rig in ("landing", "thesis") for geo in ("face_on", "oblique") for c in BINS_M]
    bar = tqdm(total=len(cases) * n_per_bin, disable=not progress, desc="frames", mininterval=2)
    key = 0
    for rig, geo, c in cases:
        chain = chain_for(rig)
        # one pipeline per case and mode, as a node hovering in that bin keeps one: the track is reset
        # before every frame (no prior, no ROI), the running corner-noise estimate is kept (issue 21)
        pipes = {(label, mode): VpsPipeline(BOARD, chain, config) for label, config in configs.items()
                 for mode in ("unaided", "aided")}
        for _ in range(n_per_bin):
            key += 1
            d = float(rng.uniform(c - 0.25, c + 0.25))
            truth = camera_pose(rng, d, geo == "oblique").inverse()
            # hovering is never still: a linear motion blur of up to MAX_BLUR_PX, any direction
            sim.effects = Effects(**STREAM, seed=seed, motion_blur_px=float(rng.uniform(0, MAX_BLUR_PX)),
                                  motion_blur_angle_deg=float(rng.uniform(0, 180)))
            f = sim.frame_at_pose(truth, t=key / 30.0)
            gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
            vt = chain.vehicle(truth)
            noise = np.radians(ATT_SIGMA_DEG) * rng.normal(size=2)
            att = Attitude(0.0, quaternion_from_matrix(so3_exp([noise[0], noise[1], 0.0]) @ vt.R),
                           np.eye(2) * math.radians(ATT_SIGMA_DEG) ** 2)
            for label in configs:
                rec = {"rig": rig, "geometry": geo, "bin_m": float(c), "range_m": d,
                       "visible": f.all_corners_visible,
                       # the attitude's own tilt error as a vehicle position error (lever arm = the range)
                       "attitude_floor_pct": float(100 * np.linalg.norm(noise))}
                for mode, a in (("unaided", None), ("aided", (att, AidingState.AIDED))):
                    pipe = pipes[label, mode]
                    pipe.reset()  # every frame on its own: no track
                    res = pipe.process(gray, camera, key / 30.0, attitude=a)
                    rec[f"{mode}_ok"] = bool(res.detected)
                    rec[f"{mode}_state"] = str(res.aiding)
                    if res.detected:
                        e = pose_error(res.vehicle_in_map.R, res.vehicle_in_map.t, vt.R, vt.t)
                        rec[f"{mode}_err_pct"] = float(100 * np.linalg.norm(e[:3]) / d)
                        rec[f"{mode}_nees6"] = nees(e, res.vehicle_cov) / 6
                        et = pose_error(res.target_in_cam.R, res.target_in_cam.t, truth.R, truth.t)
                        rec[f"{mode}_nees6_target"] = nees(et, res.target_cov) / 6
                        rec[f"{mode}_err6"] = e.tolist()
                        rec[f"{mode}_sd6"] = np.sqrt(np.diag(res.vehicle_cov)).tolist()
                recs[label].append(rec)
            bar.update()
    bar.close()
    return recs


def table(recs: list[dict]) -> list[dict]:
    rows = []
    for rig in ("landing", "thesis"):
        for geo in ("face_on", "oblique"):
            for c in BINS_M:
                sel = [r for r in recs if r["rig"] == rig and r["geometry"] == geo and r["bin_m"] == float(c)]
                row = {"rig": rig, "geometry": geo, "bin_m": float(c), "frames": len(sel),
                       "attitude_floor_pct": float(np.mean([r["attitude_floor_pct"] for r in sel])) if sel
                       else math.nan}
                for mode in ("unaided", "aided"):
                    ok = [r for r in sel if r[f"{mode}_ok"]]
                    e = np.array([r[f"{mode}_err_pct"] for r in ok])
                    n6 = np.array([r[f"{mode}_nees6"] for r in ok])
                    row[f"{mode}_det_pct"] = 100.0 * len(ok) / max(len(sel), 1)
                    row[f"{mode}_err_mean_pct"] = float(e.mean()) if e.size else math.nan
                    row[f"{mode}_err_median_pct"] = float(np.median(e)) if e.size else math.nan
                    n6t = np.array([r[f"{mode}_nees6_target"] for r in ok])
                    row[f"{mode}_nees6_mean"] = float(n6.mean()) if n6.size else math.nan
                    row[f"{mode}_nees6_median"] = float(np.median(n6)) if n6.size else math.nan
                    row[f"{mode}_nees6_target_mean"] = float(n6t.mean()) if n6t.size else math.nan
                    row[f"{mode}_nees6_over10_pct"] = float(100 * np.mean(n6 > 10)) if n6.size else math.nan
                    row[f"{mode}_nees6_target_over10_pct"] = float(100 * np.mean(n6t > 10)) if n6t.size else math.nan
                    if mode == "aided":
                        row["aided_used_pct"] = 100.0 * sum(r["aided_state"] == "aided" for r in ok) / max(len(ok), 1)
                rows.append(row)
    return rows


def _f(x: float, fmt: str = "5.2f") -> str:
    return format(x, fmt) if math.isfinite(x) else "  -  "


def print_table(rows: list[dict]) -> None:
    print(f"\nVehicle (base_link in map) position error, % of range, and NEES/6 (honest = 1, goal 0.5-2); "
          f"attitude noise {ATT_SIGMA_DEG} deg")
    print("  rig      geometry  bin m | n  | det% u/a  | err % mean u / a  | err % median u / a | "
          "NEES/6 mean u / a | NEES/6 median u / a | aided % | att. floor %")
    for r in rows:
        print(f"  {r['rig']:8s} {r['geometry']:8s} {r['bin_m']:4.1f}  | {r['frames']:2d} | "
              f"{r['unaided_det_pct']:3.0f} {r['aided_det_pct']:3.0f}   | "
              f"{_f(r['unaided_err_mean_pct'])} / {_f(r['aided_err_mean_pct'])}   | "
              f"{_f(r['unaided_err_median_pct'])} / {_f(r['aided_err_median_pct'])}    | "
              f"{_f(r['unaided_nees6_mean'])} / {_f(r['aided_nees6_mean'])}   | "
              f"{_f(r['unaided_nees6_median'])} / {_f(r['aided_nees6_median'])}     | "
              f"{_f(r['aided_used_pct'], '3.0f')}     | {_f(r['attitude_floor_pct'])}")


def print_compare(by_window: dict[str, list[dict]]) -> None:
    """NEES/6 (mean) of the target pose and the vehicle pose, unaided / aided, and the share of frames above
    10, per bin, for each config (noise window, calibration sigma), on the same frames."""
    ws = list(by_window)
    print(f"\nNEES/6 mean by config {' vs '.join(map(str, ws))} (same frames; goal 0.5-2 in every bin, "
          "<= 1 % of frames above 10); target = vps/target/pose, vehicle = vps/vehicle/pose_cov, u / a")
    print("  rig      geometry  bin m | " + " | ".join(f"{w}: target u / a, vehicle u / a, >10 %" for w in ws))
    for i, r in enumerate(by_window[ws[0]]):
        cells = []
        for w in ws:
            q = by_window[w][i]
            over = max(q[f"{m}_nees6{k}_over10_pct"] for m in ("unaided", "aided") for k in ("", "_target"))
            cells.append(f"{_f(q['unaided_nees6_target_mean'])} / {_f(q['aided_nees6_target_mean'])}, "
                         f"{_f(q['unaided_nees6_mean'])} / {_f(q['aided_nees6_mean'])}, {_f(over, '4.0f')}")
        print(f"  {r['rig']:8s} {r['geometry']:8s} {r['bin_m']:4.1f}  | " + " | ".join(cells))
    for w in ws:
        rows = by_window[w]
        keys = [f"{m}_nees6{k}_mean" for m in ("unaided", "aided") for k in ("", "_target")]
        outside = sum(not 0.5 <= r[k] <= 2.0 for r in rows for k in keys if math.isfinite(r[k]))
        over = sum(r[f"{m}_nees6{k}_over10_pct"] > 1.0 for r in rows for m in ("unaided", "aided")
                   for k in ("", "_target") if math.isfinite(r[f"{m}_nees6{k}_over10_pct"]))
        print(f"  {w}: {outside} of {len(rows) * len(keys)} bin means outside 0.5-2, {over} with > 1 % of frames "
              "above 10")


def verdicts(rows: list[dict]) -> dict:
    out = {}
    for rig in ("landing", "thesis"):
        sel = [r for r in rows if r["rig"] == rig]
        out[rig] = {
            "aided_err_mean_max_pct": max(r["aided_err_mean_pct"] for r in sel),
            "aided_err_median_max_pct": max(r["aided_err_median_pct"] for r in sel),
            "unaided_err_mean_max_pct": max(r["unaided_err_mean_pct"] for r in sel),
            "nees6_bins_outside_0.5_2": sum(not 0.5 <= r[f"{m}_nees6_mean"] <= 2.0 for r in sel
                                            for m in ("unaided", "aided")),
            "face_on_2.5_4m_ratio_unaided_over_aided": float(np.median(
                [r["unaided_err_mean_pct"] / r["aided_err_mean_pct"] for r in sel
                 if r["geometry"] == "face_on" and r["bin_m"] >= 2.5])),
        }
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(13, 8.5), sharex=True)
    for j, rig in enumerate(("landing", "thesis")):
        for geo, ls in (("face_on", "-"), ("oblique", "--")):
            sel = [r for r in rows if r["rig"] == rig and r["geometry"] == geo]
            c = [r["bin_m"] for r in sel]
            ax[0, j].plot(c, [r["unaided_err_mean_pct"] for r in sel], "r" + ls, marker="o", label=f"unaided {geo}")
            ax[0, j].plot(c, [r["aided_err_mean_pct"] for r in sel], "b" + ls, marker="o", label=f"aided {geo}")
            ax[1, j].plot(c, [r["unaided_nees6_mean"] for r in sel], "r" + ls, marker="o", label=f"unaided {geo}")
            ax[1, j].plot(c, [r["aided_nees6_mean"] for r in sel], "b" + ls, marker="o", label=f"aided {geo}")
        sel = [r for r in rows if r["rig"] == rig and r["geometry"] == "face_on"]
        ax[0, j].plot([r["bin_m"] for r in sel], [r["attitude_floor_pct"] for r in sel], color="0.5", ls="-.",
                      label="attitude noise x range (floor)")
        ax[0, j].axhline(GOAL_PCT, color="k", ls=":", label="goal 1 %")
        ax[0, j].set(title=f"{rig}: vehicle position error (mean, % of range)", ylabel="%", yscale="log")
        ax[1, j].axhspan(0.5, 2.0, color="g", alpha=0.1, label="0.5-2")
        ax[1, j].set(title=f"{rig}: NEES / 6 (mean)", xlabel="range (m)", yscale="log")
        ax[0, j].legend(fontsize=7)
        ax[1, j].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_vps_aiding", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="8 frames per bin, 15 calibration views")
    p.add_argument("--frames-per-bin", type=int, default=None)
    p.add_argument("--true-camera", action="store_true", help="use the renderer's true camera model, not ours")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--noise-windows", default="30",
                   help="comma-separated CovarianceModel.noise_window values, each run on the same frames; 0 = each "
                   "frame's residuals alone (before issue 21), 30 = the default running estimate")
    p.add_argument("--calib-sigma", default="own",
                   help="comma-separated calibration uncertainty rules, each run on the same frames: 'fallback' = the "
                   "fixed cov_focal_sigma_rel / cov_principal_sigma_px defaults, 'own' = the calibration's own "
                   "(calibrate_camera's report camera.std; zero for the true camera, whose model is exact), "
                   "'zero' = no calibration term (a diagnostic: what the pixel noise alone gives)")
    p.add_argument("--out", type=Path, default=ROOT / "bench_results")
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    if args.true_camera:
        camera, calib = TRUE_CAMERA, {"true_camera": True, "std": (0.0, 0.0, 0.0, 0.0)}
    else:
        print("calibrating with calibrate_camera on a rendered set ...", flush=True)
        with tempfile.TemporaryDirectory(prefix="bench_vps_aiding_") as tmp:
            camera, calib = calibrate(15 if args.quick else 25, Path(tmp))
        print(f"  fx {calib['fx_err_pct']:+.2f} %, fy {calib['fy_err_pct']:+.2f} %, cx {calib['cx_err_px']:+.2f} px, "
              f"cy {calib['cy_err_px']:+.2f} px, k1 {calib['k1']:.4f} (true {calib['k1_true']:.4f}); reported "
              "1-sigma fx fy cx cy " + ", ".join(f"{x:.2f}" for x in calib["std"]) + " px", flush=True)
    n = args.frames_per_bin or (8 if args.quick else 20)
    windows = [int(w) for w in args.noise_windows.split(",")]
    sigmas = args.calib_sigma.split(",")
    if not set(sigmas) <= {"own", "fallback", "zero"}:
        p.error(f"--calib-sigma: 'own', 'fallback' or 'zero', got {args.calib_sigma!r}")
    rule = {"own": tuple(calib["std"]), "fallback": None, "zero": (0.0, 0.0, 0.0, 0.0)}
    configs = {f"w{w}/{sg}": PipelineConfig(covariance=CovarianceModel(noise_window=w, intrinsics_sigma_px=rule[sg]))
               for w in windows for sg in sigmas}
    print(f"configs {', '.join(configs)} on the same frames ...", flush=True)
    recs_by = run(camera, n, args.seed, progress=True, configs=configs)
    by_config = {label: (r, table(r)) for label, r in recs_by.items()}
    recs, rows = by_config[list(configs)[-1]]
    print_table(rows)
    if len(configs) > 1:
        print_compare({w: rw for w, (_, rw) in by_config.items()})
    v = verdicts(rows)
    for rig, s in v.items():
        print(f"  {rig}: worst bin aided mean {s['aided_err_mean_max_pct']:.2f} % (median "
              f"{s['aided_err_median_max_pct']:.2f} %), unaided {s['unaided_err_mean_max_pct']:.2f} %; face-on "
              f"2.5-4 m unaided/aided {s['face_on_2.5_4m_ratio_unaided_over_aided']:.1f}x; NEES/6 bins outside 0.5-2: "
              f"{s['nees6_bins_outside_0.5_2']}")
    result = {"bench": "vps_aiding", "quick": args.quick, "frames_per_bin": n, "attitude_sigma_deg": ATT_SIGMA_DEG,
              "oblique_deg": OBLIQUE_DEG, "calibration": {k: v for k, v in calib.items() if k != "yaml"},
              "bins": rows, "verdicts": v, "frames": recs, "wall_s": round(time.monotonic() - t0, 1),
              "bins_by_config": {w: rw for w, (_, rw) in by_config.items()}}
    (args.out / "vps_aiding.json").write_text(json.dumps(result, indent=1, default=float))
    plot(rows, args.out / "vps_aiding.png")
    print(f"\nwrote {args.out / 'vps_aiding.json'} and {args.out / 'vps_aiding.png'} in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
