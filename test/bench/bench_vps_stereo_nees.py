#!/usr/bin/env python3
"""bench_vps_stereo_nees: the covariance's honesty on real images, checked by a rigid stereo rig (issue 21 item 3).

Data: OpenCV's own stereo sample (``../shared/data/opencv_calib/samples_data``: 13 pairs ``leftNN.jpg`` /
``rightNN.jpg``, 640 x 480, a 9 x 6 chessboard; square size unknown, taken as 25 mm: the NEES does not
depend on it). Each camera is calibrated on its own images with plain ``cv2.calibrateCameraExtended``.

The two cameras are bolted together, so the relative pose ``T_right_from_left = T_board_in_right @
T_board_in_left^-1`` is the same in every pair: its scatter over the pairs is an error the pipeline never
sees. Per pair, our pipeline (:class:`rpa_vps.vps.VpsPipeline`) gives the board's pose in each camera with
its covariance; both are carried into the relative pose (numerical Jacobian, the two cameras
independent), and the pair's deviation from the mean of the OTHER pairs (leave one out) is whitened by
that covariance plus the mean's own: NEES/6, honest = 1. Run per corner-noise window
(``CovarianceModel.noise_window``): 0 = each frame's residuals alone (before issue 21), 30 = the default;
and per calibration uncertainty rule: 'fallback' = the fixed ``cov_focal_sigma_rel`` / ``cov_principal_sigma_px``,
'own' = each calibration's own 1-sigma (``calibrateCameraExtended``, what calibrate_camera reports).

Writes bench_results/vps_stereo_nees.json. Takes a few seconds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_vps.vps import FrameChain, VpsPipeline, nees, pose_error, pose_from_xyz_rpy_deg
from rpa_vps.vps.pipeline import PipelineConfig
from rpa_vps.vps.pose import CovarianceModel

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "opencv_calib" / "samples_data"
BOARD = ChessboardTarget(9, 6, 0.025)


def calibrate(files: list[Path]) -> tuple[CameraModel, tuple[float, float, float, float]]:
    """The camera and its 1-sigma fx fy cx cy (px), as calibrate_camera reports them (calibrateCameraExtended)."""
    obj, img, size = [], [], None
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        size = g.shape[::-1]
        ok, c = cv2.findChessboardCorners(g, BOARD.pattern_size)
        if ok:
            c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
            obj.append(BOARD.object_points.astype(np.float32))
            img.append(c)
    _, K, D, _, _, std, _, _ = cv2.calibrateCameraExtended(obj, img, size, None, None)
    sigma = tuple(float(x) for x in np.asarray(std).ravel()[:4])
    return CameraModel(width=size[0], height=size[1], K=K, D=D.ravel()), sigma


def relative(a: Pose, b: Pose) -> Pose:
    """``T_right_from_left`` from the board in the left (``a``) and in the right camera (``b``)."""
    return b @ a.inverse()


def perturbed(p: Pose, d: np.ndarray) -> Pose:
    return Pose(so3_exp(d[3:]) @ p.R, p.t + d[:3])  # the module's convention: fixed-axes left perturbation


def relative_cov(a: Pose, ca: np.ndarray, b: Pose, cb: np.ndarray, h: float = 1e-6) -> np.ndarray:
    base = relative(a, b)
    J = np.zeros((6, 12))
    for i in range(12):
        d = np.zeros(12)
        d[i] = h
        r = relative(perturbed(a, d[:6]), perturbed(b, d[6:]))
        J[:, i] = pose_error(r.R, r.t, base.R, base.t) / h
    C = np.zeros((12, 12))
    C[:6, :6], C[6:, 6:] = ca, cb
    return J @ C @ J.T


def run(window: int, sigma_rule: str, cams: dict[str, tuple[CameraModel, tuple]],
        pairs: list[tuple[Path, Path]]) -> dict:
    """``sigma_rule``: 'fallback' (the fixed CovarianceModel defaults) or 'own' (each calibration's 1-sigma)."""
    pipes = {side: VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (0, 0, 0))),
                               PipelineConfig(covariance=CovarianceModel(
                                   noise_window=window, intrinsics_sigma_px=sig if sigma_rule == "own" else None)))
             for side, (_, sig) in cams.items()}
    rel, cov = [], []
    for k, (fl, fr) in enumerate(pairs):
        out = {}
        for side, f in (("left", fl), ("right", fr)):
            pipes[side].reset()
            res = pipes[side].process(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), cams[side][0], float(k))
            out[side] = res if res.detected else None
        if out["left"] is None or out["right"] is None:
            continue
        a, b = out["left"].target_in_cam, out["right"].target_in_cam
        rel.append(relative(a, b))
        cov.append(relative_cov(a, out["left"].target_cov, b, out["right"].target_cov))
    n6 = []
    for i, (r, c) in enumerate(zip(rel, cov, strict=True)):
        others = [j for j in range(len(rel)) if j != i]
        # the mean of the others: a reference whose own scatter is about 1/(n-1) of one pair's
        ref = rel[others[0]]
        devs = np.array([pose_error(rel[j].R, rel[j].t, ref.R, ref.t) for j in others])
        mean = perturbed(ref, devs.mean(axis=0))
        c_mean = sum(cov[j] for j in others) / len(others) ** 2
        n6.append(nees(pose_error(r.R, r.t, mean.R, mean.t), c + c_mean) / 6)
    n6 = np.array(n6)
    scatter = np.std([pose_error(r.R, r.t, rel[0].R, rel[0].t) for r in rel], axis=0, ddof=1)
    sd = np.sqrt(np.mean([np.diag(c) for c in cov], axis=0))
    return {"window": window, "calib_sigma": sigma_rule, "pairs": len(rel),
            "nees6_mean": float(n6.mean()), "nees6_median": float(np.median(n6)),
            "nees6_max": float(n6.max()), "over10_pct": float(100 * np.mean(n6 > 10)), "nees6": n6.tolist(),
            "scatter_mm_mrad": (1e3 * scatter).tolist(), "predicted_sd_mm_mrad": (1e3 * sd).tolist()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_vps_stereo_nees", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="(the same: it is quick)")
    p.add_argument("--noise-windows", default="0,30")
    p.add_argument("--calib-sigma", default="fallback,own",
                   help="calibration uncertainty rules: 'fallback' = the fixed defaults, 'own' = each calibration's "
                   "1-sigma (calibrateCameraExtended, as calibrate_camera reports it)")
    p.add_argument("--out", type=Path, default=ROOT / "bench_results")
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    left = sorted(DATA.glob("left[0-9]*.jpg"))
    pairs = [(f, f.with_name(f.name.replace("left", "right"))) for f in left]
    pairs = [(a, b) for a, b in pairs if b.exists()]
    if not pairs:
        raise SystemExit(f"bench_vps_stereo_nees: no stereo pairs in {DATA}")
    cams = {"left": calibrate([a for a, _ in pairs]), "right": calibrate([b for _, b in pairs])}
    for side, (_, sig) in cams.items():
        print(f"  {side}: calibration 1-sigma fx fy cx cy " + ", ".join(f"{x:.2f}" for x in sig) + " px")
    rows = [run(int(w), sg, cams, pairs) for w in args.noise_windows.split(",") for sg in args.calib_sigma.split(",")]
    print(f"\nStereo rig NEES/6 of T_right_from_left, each pair against the mean of the others ({len(pairs)} pairs, "
          "honest = 1, goal 0.5-2, <= 1 % above 10)")
    print("  noise window | calib sigma | pairs | NEES/6 mean / median / max | > 10 % | scatter x y z mm, r p y mrad | "
          "predicted sd (same)")
    for r in rows:
        print(f"  {r['window']:12d} | {r['calib_sigma']:11s} | {r['pairs']:5d} | "
              f"{r['nees6_mean']:6.2f} / {r['nees6_median']:6.2f} / "
              f"{r['nees6_max']:6.1f}  | {r['over10_pct']:5.1f}  | "
              + " ".join(f"{v:5.2f}" for v in r["scatter_mm_mrad"]) + " | "
              + " ".join(f"{v:5.2f}" for v in r["predicted_sd_mm_mrad"]))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vps_stereo_nees.json").write_text(json.dumps({"bench": "vps_stereo_nees", "rows": rows}, indent=1))
    print(f"\nwrote {args.out / 'vps_stereo_nees.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
