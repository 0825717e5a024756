"""Pose availability on a descent to touchdown: the ChArUco pad against the chessboard (issue 15 item 5).

The ``landing`` trajectory (:func:`rpa_sim.render.landing`): 4 m down to 0.15 m above the pad over
``--duration`` s (default 20), easing in and out, starting 0.35 / -0.25 m off the centre, with a
wind-like sway, +-3 deg of roll/pitch and 60 deg of yaw. Rendered at 1280x720 and 30 fps
(supersampling 2; HFOV 70 deg, plumb_bob k1 = -0.25, k2 = 0.05; a Wi-Fi drone camera's effects:
blur 0.8 px, noise 2 DN, JPEG 80), every frame through the same VpsPipeline.

Pads (same width, lying face up, the same trajectory relative to their centre):
  charuco     - the nested ChArUco pad (rpa_camera.target.nested_pad): 1.02 m, 8 x 8 squares of
                12 cm (DICT_4X4 markers of 9 cm) with a 6 x 6 board of 3 cm squares over its centre;
                through VpsPipeline (rpa_vps.vps.charuco + solve_pose + gates);
  chessboard  - the baseline target: a 9 x 6 inner-corner chessboard of 9.6 cm squares (0.96 m wide,
                0.77 m with its border) through the same VpsPipeline (the suite's chessboard detector);
  opencv      - plain OpenCV on the ChArUco frames, the tutorial's way: per board
                ``CharucoDetector.detectBoard`` (its own marker search), ``matchImagePoints``,
                then one iterative ``solvePnP`` with the true K and D on all boards' points.

A frame "holds a pose" when the method returns one (the pipeline: accepted by its gates). Gap:
the longest time between consecutive frames with a pose (the start and the end count as poses
missing before / after). Error: |t - t_true| / range of the target in the camera frame; vehicle
error: the same for the camera in the target frame (``-R^T t``, what the autopilot is sent; the
weakly observed tilt of a small pad seen face-on shows here). Goal:
>= 99 % of frames and no gap over 100 ms on the charuco pad. Prints a table, writes
bench_results/landing.json and landing.png (availability and error vs height). ``--quick``: 8 s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget, nested_pad
from rpa_sim.render import Effects, SimCamera, landing
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, FrameChain, pose_from_xyz_rpy_deg
from rpa_vps.vps.pipeline import VpsPipeline

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "landing.json"
W, H = 1280, 720
CAM = CameraModel.from_fov(W, H, 70.0, D=(-0.25, 0.05, 0.0, 0.0, 0.0), camera_name="sim")
PAD = nested_pad()
BOARD = ChessboardTarget(9, 6, 0.096)
EFFECTS = Effects(blur_sigma_px=0.8, noise_sigma_dn=2.0, jpeg_quality=80, seed=1)
BINS = [(4.0, 3.0), (3.0, 2.0), (2.0, 1.0), (1.0, 0.5), (0.5, 0.3), (0.3, 0.15)]
METHODS = ("charuco", "chessboard", "opencv")


class OpenCvCharuco:
    """Plain OpenCV, per board: detectBoard, matchImagePoints, one solvePnP (SOLVEPNP_ITERATIVE)."""

    def __init__(self) -> None:
        self.boards = []
        for lv in PAD.levels:
            b = lv.board.cv_board()
            # OpenCV's board origin is one square up-left of the first inner corner
            shift = lv.origin_m - np.array([lv.board.square_size_m, lv.board.square_size_m, 0.0])
            self.boards.append((b, cv2.aruco.CharucoDetector(b), shift, lv))

    def pose(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        objs, imgs = [], []
        for b, det, shift, lv in self.boards:
            cc, ci, _, _ = det.detectBoard(gray)
            if ci is None or len(ci) == 0:
                continue
            keep = lv.index[np.asarray(ci).reshape(-1)] >= 0  # corners the inner board overprints
            obj, img = b.matchImagePoints(cc, ci)
            objs.append(obj.reshape(-1, 3)[keep] + shift)
            imgs.append(img.reshape(-1, 2)[keep])
        if not objs or sum(len(o) for o in objs) < 4:
            return None
        ok, rvec, tvec = cv2.solvePnP(np.vstack(objs), np.vstack(imgs), CAM.K, CAM.dist_coeffs)
        if not ok:
            return None
        return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


def run(duration_s: float, fps: float) -> dict:
    traj_pad = landing(PAD, 4.0, 0.15, duration_s)
    traj_board = landing(BOARD, 4.0, 0.15, duration_s)
    sims = {"charuco": SimCamera(CAM, PAD, traj_pad, EFFECTS, supersampling=2),
            "chessboard": SimCamera(CAM, BOARD, traj_board, EFFECTS, supersampling=2)}
    down = pose_from_xyz_rpy_deg([0.0, 0.0, 0.0], CAMERA_DOWN_RPY_DEG)
    pipes = {"charuco": VpsPipeline(PAD, FrameChain(PAD, down)),
             "chessboard": VpsPipeline(BOARD, FrameChain(BOARD, down))}
    plain = OpenCvCharuco()
    n = round(duration_s * fps) + 1
    rec = {m: {"ok": np.zeros(n, bool), "err": np.full(n, np.nan), "veh": np.full(n, np.nan),
               "ms": np.full(n, np.nan)} for m in METHODS}
    heights = np.zeros(n)
    ts = np.arange(n) / fps
    for k in tqdm(range(n), desc="landing frames", unit="frame", file=sys.stdout, mininterval=5.0):
        t = float(ts[k])
        heights[k] = -(traj_pad.pose(t).t[2] - PAD.center[2])
        for name, sim in sims.items():
            f = sim.frame(t)
            gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
            truth = f.T_target_in_cam
            runs = [(name, lambda g=gray, nm=name, tt=t: _pipe(pipes[nm], g, tt))]
            if name == "charuco":
                runs.append(("opencv", lambda g=gray: plain.pose(g)))
            for m, fn in runs:
                t0 = time.perf_counter()
                got = fn()
                rec[m]["ms"][k] = (time.perf_counter() - t0) * 1e3
                if got is not None:
                    rec[m]["ok"][k] = True
                    rng = np.linalg.norm(truth.t)
                    rec[m]["err"][k] = np.linalg.norm(got[1] - truth.t) / rng
                    rec[m]["veh"][k] = np.linalg.norm(got[0].T @ got[1] - truth.R.T @ truth.t) / rng
    return summarise(rec, heights, ts, fps, duration_s)


def _pipe(pipe: VpsPipeline, gray: np.ndarray, t: float):
    res = pipe.process(gray, CAM, t)
    return (res.target_in_cam.R, res.target_in_cam.t) if res.detected else None


def longest_gap_s(ok: np.ndarray, ts: np.ndarray, period: float) -> float:
    """Longest time between consecutive poses; a missing first / last frame counts from the ends."""
    t_ok = np.concatenate([[ts[0] - period], ts[ok], [ts[-1] + period]])
    return float(np.max(np.diff(t_ok)) - period)


def summarise(rec: dict, heights: np.ndarray, ts: np.ndarray, fps: float, duration_s: float) -> dict:
    out = {"config": {"width": W, "height": H, "fps": fps, "duration_s": duration_s, "frames": len(ts),
                      "pad": PAD.description, "pad_size_m": PAD.size_m, "chessboard": BOARD.description,
                      "chessboard_size_m": BOARD.size_m, "effects": "blur 0.8 px, noise 2 DN, JPEG 80",
                      "trajectory": "landing 4 m -> 0.15 m"},
           "methods": {}, "heights_m": heights.round(4).tolist()}
    for m, r in rec.items():
        ok = r["ok"]
        bins = {}
        for hi, lo in BINS:
            sel = (heights <= hi) & (heights >= lo - 1e-9)
            e = r["err"][sel & ok]
            v = r["veh"][sel & ok]
            bins[f"{hi:g}-{lo:g} m"] = {"frames": int(sel.sum()),
                                        "availability": float(ok[sel].mean()) if sel.any() else None,
                                        "median_err_pct": float(np.median(e) * 100) if e.size else None,
                                        "median_vehicle_err_pct": float(np.median(v) * 100) if v.size else None}
        gap = longest_gap_s(ok, ts, 1.0 / fps)
        e = r["err"][ok]
        out["methods"][m] = {
            "availability": float(ok.mean()), "longest_gap_ms": gap * 1e3,
            "gaps_over_100ms": int(_gaps_over(ok, ts, 1.0 / fps, 0.1)),
            "median_err_pct": float(np.median(e) * 100) if e.size else None,
            "p95_err_pct": float(np.percentile(e, 95) * 100) if e.size else None,
            "median_vehicle_err_pct": float(np.median(r["veh"][ok]) * 100) if e.size else None,
            "p95_vehicle_err_pct": float(np.percentile(r["veh"][ok], 95) * 100) if e.size else None,
            "median_ms": float(np.nanmedian(r["ms"])), "p95_ms": float(np.nanpercentile(r["ms"], 95)),
            "lowest_pose_height_m": float(heights[ok].min()) if ok.any() else None,
            "bins": bins, "ok": ok.tolist(), "err": [None if math.isnan(x) else float(x) for x in r["err"]],
            "vehicle_err": [None if math.isnan(x) else float(x) for x in r["veh"]]}
    c, b = out["methods"]["charuco"], out["methods"]["chessboard"]
    out["goal"] = {"availability >= 0.99": c["availability"] >= 0.99,
                   "longest gap <= 100 ms": c["longest_gap_ms"] <= 100.0}
    out["ratios"] = {"charuco / chessboard availability": c["availability"] / max(b["availability"], 1e-9),
                     "charuco / opencv median error": ((c["median_err_pct"] or math.nan)
                                                       / (out["methods"]["opencv"]["median_err_pct"] or math.nan)),
                     "charuco / opencv median ms": c["median_ms"] / out["methods"]["opencv"]["median_ms"]}
    return out


def _gaps_over(ok: np.ndarray, ts: np.ndarray, period: float, limit_s: float) -> int:
    t_ok = np.concatenate([[ts[0] - period], ts[ok], [ts[-1] + period]])
    return int(np.sum(np.diff(t_ok) - period > limit_s + 1e-9))


def table(res: dict) -> str:
    lines = [f"{'method':<11} {'poses':>7} {'longest gap':>12} {'gaps>100ms':>10} {'lowest':>7} "
             f"{'err med':>8} {'err p95':>8} {'veh med':>8} {'veh p95':>8} {'ms med':>7} {'ms p95':>7}"]
    for m, r in res["methods"].items():
        low = "-" if r["lowest_pose_height_m"] is None else f"{r['lowest_pose_height_m']:.2f} m"
        med = "-" if r["median_err_pct"] is None else f"{r['median_err_pct']:.3f}%"
        p95 = "-" if r["p95_err_pct"] is None else f"{r['p95_err_pct']:.3f}%"
        vm = "-" if r["median_vehicle_err_pct"] is None else f"{r['median_vehicle_err_pct']:.2f}%"
        vp = "-" if r["p95_vehicle_err_pct"] is None else f"{r['p95_vehicle_err_pct']:.2f}%"
        lines.append(f"{m:<11} {r['availability'] * 100:6.1f}% {r['longest_gap_ms']:9.0f} ms "
                     f"{r['gaps_over_100ms']:>10} {low:>7} {med:>8} {p95:>8} {vm:>8} {vp:>8} {r['median_ms']:7.1f} "
                     f"{r['p95_ms']:7.1f}")
    lines.append("")
    lines.append(f"{'height bin':<12}" + "".join(f"{m + ' poses / err / vehicle':>34}" for m in res["methods"]))
    for key in res["methods"]["charuco"]["bins"]:
        row = f"{key:<12}"
        for r in res["methods"].values():
            b = r["bins"][key]
            av = "-" if b["availability"] is None else f"{b['availability'] * 100:.1f}%"
            er = "-" if b["median_err_pct"] is None else f"{b['median_err_pct']:.3f}%"
            ve = "-" if b["median_vehicle_err_pct"] is None else f"{b['median_vehicle_err_pct']:.2f}%"
            row += f"{av + ' / ' + er + ' / ' + ve:>34}"
        lines.append(row)
    return "\n".join(lines)


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.array(res["heights_m"])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, (m, r) in enumerate(res["methods"].items()):
        ok = np.array(r["ok"], float)
        a1.plot(h, ok * (1 - 0.04 * i), ".", ms=3, label=f"{m} ({r['availability'] * 100:.1f} %)")
        e = np.array([np.nan if x is None else x for x in r["err"]], float) * 100
        a2.semilogy(h, e, ".", ms=3, label=m)
    a1.set_ylabel("pose held (1) / not (0)")
    a1.set_title("Landing 4 m -> 0.15 m, 1280x720 @ 30 fps: pose availability vs height")
    a1.legend(loc="center right")
    a2.set_ylabel("|t error| / range (%)")
    a2.set_xlabel("height above the pad (m)")
    a2.invert_xaxis()
    a2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="an 8 s descent")
    p.add_argument("--duration", type=float, default=20.0, help="descent time (s), default 20")
    p.add_argument("--fps", type=float, default=30.0)
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    res = run(8.0 if args.quick else args.duration, args.fps)
    print(table(res))
    print("goal (charuco):", ", ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in res["goal"].items()))
    print("ratios:", ", ".join(f"{k} {v:.2f}" for k, v in res["ratios"].items()))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=1))
    png = OUT.with_name("landing.png")
    plot(res, png)
    print(f"wrote {OUT.relative_to(ROOT)} and {png.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
