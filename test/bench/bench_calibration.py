"""Camera calibration at 1280x720: how long a 20-view calibration takes, and what the
board detectors cost per view.

    ./rpa bench calibration [--quick]

Camera: the thesis rig's sim camera (1280x720, HFOV 70 deg, plumb_bob k1=-0.25 k2=0.05,
small tangential terms); board 7x5 inner corners, 28 mm squares. 20 views planned by
``varied_view_set`` (randomised distances and tilts over the whole frame, the thesis's
best kind of set), rendered with blur 0.6 px and noise 2 DN. Empty frames: the same
camera with the board out of view, over a plain grey and over a cluttered background.

Measured, in this run:
  detection per view  classic (findChessboardCorners + adaptive cornerSubPix), classic with
                      CALIB_CB_FAST_CHECK, and findChessboardCornersSB (+ the same cornerSubPix);
                      on the 20 board views and on the two empty frames;
  calibration         rpa_camera.calibration.calibrate on the 20 detected views (pinhole, fisheye),
                      the whole pipeline (detect + calibrate + checks) and the report (YAML,
                      JSON, 3 PNGs);
  baseline            OpenCV's sample recipe in plain cv2: findChessboardCorners, cornerSubPix
                      11x11, calibrateCamera; ratios are ours / baseline.
Also recorded: how close each calibration comes to the true camera.

The machine is shared with other engineers' jobs on 2 cores: numbers are noisy; medians.
Prints a table and writes bench_results/calibration.json.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from rpa_camera.calibration.detect import DetectorConfig, find_corners, to_gray8
from rpa_camera.calibration.pipeline import run
from rpa_camera.calibration.report import write_outputs
from rpa_camera.calibration.solve import CalibrationConfig, calibrate
from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.calibration_views import model_residual_px, render_set, varied_view_set, view_pose
from rpa_sim.render import Background, Effects, SimCamera

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "calibration.json"
W, H = 1280, 720
CAM = CameraModel.from_fov(W, H, 70.0, D=(-0.25, 0.05, 0.001, -0.0008, 0.0), cx=643.0, cy=357.0)
BOARD = ChessboardTarget(7, 5, 0.028)
N_VIEWS = 20


def stats(ts: list[float]) -> dict[str, float]:
    a = np.array(ts) * 1e3
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)), "max_ms": float(a.max()),
            "n": len(ts)}


def timed(fn, reps: int) -> tuple[list[float], object]:
    ts, out = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return ts, out


def baseline_detect(gray: np.ndarray):
    ok, c = cv2.findChessboardCorners(gray, BOARD.pattern_size, cv2.CALIB_CB_ADAPTIVE_THRESH |
                                      cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok:
        c = cv2.cornerSubPix(gray, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1))
    return c if ok else None


def accuracy(cam: CameraModel) -> dict[str, float]:
    resid = model_residual_px(cam, CAM, step_px=16)
    return {"fx_err_pct": 100 * (cam.fx / CAM.fx - 1), "fy_err_pct": 100 * (cam.fy / CAM.fy - 1),
            "cx_err_px": cam.cx - CAM.cx, "cy_err_px": cam.cy - CAM.cy,
            "residual_max_px": float(resid.max()), "residual_p99_px": float(np.percentile(resid, 99))}


BASE_LABEL = "baseline: cv2 classic + subpix 11"
DETECTORS = {
    "classic": lambda g: find_corners(g, BOARD, DetectorConfig("classic")),
    "classic + FAST_CHECK": lambda g: find_corners(g, BOARD, DetectorConfig("classic", fast_check=True)),
    "SB": lambda g: find_corners(g, BOARD, DetectorConfig("sb")),
    BASE_LABEL: baseline_detect,
}


def render_frames() -> tuple[list, list[np.ndarray], dict[str, np.ndarray], float]:
    """(the N_VIEWS rendered board views, their gray images, the two empty frames, render seconds)."""
    sim = SimCamera(CAM, BOARD, effects=Effects(blur_sigma_px=0.6, noise_sigma_dn=2.0, seed=4))
    t0 = time.perf_counter()
    frames = render_set(sim, varied_view_set(sim, N_VIEWS, seed=1))
    grays = [to_gray8(img) for _, img, _ in frames]
    render_s = time.perf_counter() - t0
    away = view_pose(sim, 0.5, 0.5, 0.5)
    away = type(away)(away.R, away.t + np.array([5.0, 0.0, 0.0]))  # the board 5 m to the side
    empties = {}
    for kind in ("grey", "noise"):
        esim = SimCamera(CAM, BOARD, effects=Effects(noise_sigma_dn=2.0, seed=5), background=Background(kind, seed=2))
        empties[{"grey": "plain", "noise": "clutter"}[kind]] = to_gray8(esim.frame_at_pose(away).image)
    return frames, grays, empties, render_s


def time_detectors(frames: list, grays: list[np.ndarray], empties: dict[str, np.ndarray], reps_detect: int,
                   reps_empty: int) -> tuple[dict[str, dict], dict[str, list]]:
    """Per-view detection times of every detector, interleaved (view by view, case by case) so that
    every case sees the same machine noise; and the views each one found."""
    per_view = {k: [] for k in DETECTORS}
    found = {k: [] for k in DETECTORS}
    for i, g in enumerate(grays):
        ts = {k: [] for k in DETECTORS}
        last = {}
        for _ in range(reps_detect):
            for k, fn in DETECTORS.items():
                t0 = time.perf_counter()
                last[k] = fn(g)
                ts[k].append(time.perf_counter() - t0)
        for k, t in ts.items():
            per_view[k].append(statistics.median(t))
            if last[k] is not None:
                found[k].append((frames[i][0], last[k]))
    detection: dict[str, dict] = {k: {"board": stats(per_view[k]), "found": len(found[k])} for k in DETECTORS}
    for ename, empty in empties.items():
        ts = {k: [] for k in DETECTORS}
        for _ in range(reps_empty):
            for k, fn in DETECTORS.items():
                t0 = time.perf_counter()
                det = fn(empty)
                ts[k].append(time.perf_counter() - t0)
                assert det is None, f"{k} found a board in the {ename} empty frame"
        for k in DETECTORS:
            detection[k][f"empty_{ename}"] = stats(ts[k])
    return detection, found


def time_calibrations(views: list, base_views: list, reps_cal: int) -> dict[str, dict]:
    """Ours (pinhole, fisheye) and cv2.calibrateCamera, interleaved, with their accuracy."""
    objp = BOARD.object_points.astype(np.float32)
    cal_cases = {
        "pinhole (plumb_bob, 5 coeffs)": lambda: calibrate(views, BOARD, CalibrationConfig()),
        "fisheye (equidistant)": lambda: calibrate(views, BOARD, CalibrationConfig(model="fisheye")),
        "baseline: cv2.calibrateCamera": lambda: cv2.calibrateCamera([objp] * len(base_views), base_views,
                                                                     (W, H), None, None),
    }
    cal_ts = {k: [] for k in cal_cases}
    cal_out = {}
    for _ in range(reps_cal):  # interleaved as well
        for k, fn in cal_cases.items():
            t0 = time.perf_counter()
            cal_out[k] = fn()
            cal_ts[k].append(time.perf_counter() - t0)
    calibration: dict[str, dict] = {}
    for k, out in cal_out.items():
        if k.startswith("baseline"):
            rms, K, D = out[0], out[1], np.asarray(out[2]).ravel()[:5]
            calibration[k] = {**stats(cal_ts[k]), "rms_px": rms, "views": len(base_views),
                              **accuracy(CameraModel(W, H, K, D))}
        else:
            calibration[k] = {**stats(cal_ts[k]), "rms_px": out.rms_px, "views": len(out.used_views),
                              **(accuracy(out.camera) if out.config.model == "pinhole" else {})}
    return calibration


def time_pipeline(frames: list, grays: list[np.ndarray], reps: int) -> dict[str, dict]:
    """The whole pipeline (detect + calibrate + checks) and the report it writes."""
    ts, last = timed(lambda: run(((frames[i][0], g) for i, g in enumerate(grays)), BOARD), reps)
    out: dict[str, dict] = {"pipeline: detect 20 + calibrate + checks": {
        **stats(ts), "rms_px": last.result.rms_px, "views": len(last.result.used_views),
        "warnings": [w.code for w in last.warnings]}}
    last.collector.images = {frames[i][0]: g for i, g in enumerate(grays)}
    with tempfile.TemporaryDirectory() as tmp:
        ts, _ = timed(lambda: write_outputs(last, Path(tmp) / "cam.yaml"), reps)
    out["report: YAML + JSON + 3 PNGs"] = stats(ts)
    return out


def print_tables(detection: dict[str, dict], calibration: dict[str, dict], n_views: int, reps_detect: int,
                 reps_empty: int, reps_cal: int) -> None:
    base_det = detection[BASE_LABEL]["board"]["median_ms"]
    base_cal_ms = calibration["baseline: cv2.calibrateCamera"]["median_ms"]
    print(f"\nDetection per view ({W}x{H}, median of {N_VIEWS} views x {reps_detect}; "
          f"empty frames x {reps_empty}; cases interleaved)")
    print(f"{'detector':38s} {'found':>6s} {'board ms':>9s} {'p90':>7s} {'/base':>6s} {'empty plain':>12s} "
          f"{'empty clutter':>14s}")
    for label, d in detection.items():
        print(f"{label:38s} {d['found']:>3d}/{N_VIEWS} {d['board']['median_ms']:9.1f} {d['board']['p90_ms']:7.1f} "
              f"{d['board']['median_ms'] / base_det:6.2f} {d['empty_plain']['median_ms']:12.1f} "
              f"{d['empty_clutter']['median_ms']:14.1f}")
    print(f"\nCalibration ({n_views} views, median of {reps_cal})")
    print(f"{'step':42s} {'ms':>8s} {'/base':>6s} {'RMS px':>7s} {'fx err %':>9s} {'resid max px':>12s}")
    for label, c in calibration.items():
        ratio = f"{c['median_ms'] / base_cal_ms:6.2f}" if "views" in c and "pipeline" not in label else "     -"
        fx = f"{c['fx_err_pct']:+9.3f}" if "fx_err_pct" in c else f"{'-':>9s}"
        res = f"{c['residual_max_px']:12.3f}" if "residual_max_px" in c else f"{'-':>12s}"
        rms_txt = f"{c['rms_px']:7.3f}" if "rms_px" in c else f"{'-':>7s}"
        print(f"{label:42s} {c['median_ms']:8.1f} {ratio} {rms_txt} {fx} {res}")


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    reps_detect = 1 if quick else 5
    reps_empty = 1 if quick else 3
    reps_cal = 3 if quick else 7
    print(f"calibration benchmark: {W}x{H}, HFOV {CAM.hfov_deg:.0f} deg, k1 {CAM.D[0]}, board "
          f"{BOARD.inner_cols}x{BOARD.inner_rows} x {BOARD.square_size_m * 1000:.0f} mm, {N_VIEWS} views; "
          "shared noisy 2-core machine, medians", flush=True)
    frames, grays, empties, render_s = render_frames()
    print(f"  rendered {N_VIEWS} views in {render_s:.1f} s", flush=True)
    detection, found = time_detectors(frames, grays, empties, reps_detect, reps_empty)
    for k in DETECTORS:
        print(f"  detector {k}: {len(found[k])}/{N_VIEWS} found", flush=True)
    views = found["classic"]
    base_views = [d for _, d in found[BASE_LABEL]]  # (N, 1, 2) float32 arrays
    calibration = time_calibrations(views, base_views, reps_cal)
    calibration.update(time_pipeline(frames, grays, 1 if quick else 3))
    print_tables(detection, calibration, len(views), reps_detect, reps_empty, reps_cal)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({
        "config": {"width": W, "height": H, "hfov_deg": CAM.hfov_deg, "distortion": CAM.D.tolist(),
                   "board": [BOARD.inner_cols, BOARD.inner_rows, BOARD.square_size_m], "views": N_VIEWS,
                   "effects": {"blur_sigma_px": 0.6, "noise_sigma_dn": 2.0}, "quick": quick,
                   "note": "shared 2-core machine with other jobs running: noisy; medians"},
        "render_s": render_s, "detection": detection, "calibration": calibration}, indent=2) + "\n")
    print(f"\nwrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
