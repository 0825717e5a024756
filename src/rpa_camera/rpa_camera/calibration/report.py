"""What a calibration run leaves behind: the camera_info YAML, a JSON report and PNGs.

For ``OUT.yaml`` the files are ``OUT.yaml`` (``camera_calibration_parsers`` format, the
board geometry and RMS error as leading comments), ``OUT_report.json`` (per-view error,
pose statistics, coverage, warnings), ``OUT_coverage.png`` (where the board has been in
the frame, at what sizes and tilts, and the ROS X/Y/Size/Skew bars), ``OUT_errors.png``
(reprojection error per image) and ``OUT_undistorted.png`` (one view before and after
undistortion).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rpa_camera.calibration.checks import CheckThresholds, board_mask, corner_coverage_of
from rpa_camera.calibration.coverage import coverage_progress, outside_corners
from rpa_camera.calibration.pipeline import CalibrationRun
from rpa_camera.calibration.solve import CalibrationResult, ViewResult

TOOL = "calibrate_camera (rpa_camera)"


def output_paths(yaml_path: str | Path) -> dict[str, Path]:
    yaml_path = Path(yaml_path)
    stem = yaml_path.with_suffix("")
    return {
        "camera_info": yaml_path,
        "report": Path(f"{stem}_report.json"),
        "coverage_png": Path(f"{stem}_coverage.png"),
        "errors_png": Path(f"{stem}_errors.png"),
        "undistorted_png": Path(f"{stem}_undistorted.png"),
    }


def yaml_comments(run: CalibrationRun) -> dict[str, Any]:
    r = run.result
    t = r.target
    return {
        "generated_by": f"{TOOL} {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
        "board": f"chessboard {t.inner_cols}x{t.inner_rows} inner corners, square_size_m {t.square_size_m:g}",
        "model": f"{r.config.model} ({r.camera.distortion_model}), detector {run.collector.detector.method}",
        "rms_reprojection_error_px": f"{r.rms_px:.4f}",
        "views": f"{len(r.used_views)} used, {len(r.rejected_views)} rejected, "
                 f"{run.collector.n_found} boards found in {run.collector.n_frames} frames",
        "warnings": ", ".join(w.code for w in run.warnings) or "none",
    }


def _view_dict(v: ViewResult) -> dict[str, Any]:
    return {
        "name": v.name, "used": v.used, "error_px": round(v.error_px, 5),
        "x": round(v.params.x, 4), "y": round(v.params.y, 4), "size": round(v.params.size, 4),
        "skew": round(v.params.skew, 4), "tilt_deg": round(v.tilt_deg, 2), "distance_m": round(v.distance_m, 4),
        "subpix_half_window_px": v.detection.subpix_half_window, "note": v.note,
    }


def build_report(run: CalibrationRun, files: dict[str, Path] | None = None) -> dict[str, Any]:
    r = run.result
    c = r.camera
    progress, good = coverage_progress([v.params for v in r.used_views])
    errors = [v.error_px for v in r.used_views]
    det = run.collector.detector
    return {
        "tool": TOOL,
        "created": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "image_size": [c.width, c.height],
        "board": {"type": "chessboard", "inner_cols": r.target.inner_cols, "inner_rows": r.target.inner_rows,
                  "square_size_m": r.target.square_size_m},
        "detector": {"method": det.method, "fast_check": det.fast_check,
                     "subpix_half_window_px": det.subpix_window or "adaptive", "border_px": det.border_px},
        "calibration": {"model": r.config.model, "distortion_model": c.distortion_model,
                        "fix_aspect_ratio": r.config.fix_aspect_ratio, "zero_tangent_dist": r.config.zero_tangent_dist,
                        "fix_k3": r.config.fix_k3, "reject_outliers": r.config.reject_outliers,
                        "outlier_factor": r.config.outlier_factor, "outlier_min_px": r.config.outlier_min_px,
                        "alpha": r.config.alpha, "iterations": r.iterations},
        "frames": run.collector.n_frames,
        "skipped_unreadable": [{"name": n, "reason": why} for n, why in run.collector.skipped],
        "boards_found": run.collector.n_found,
        "views_used": len(r.used_views),
        "views_rejected": [v.name for v in r.rejected_views],
        "rms_px": round(r.rms_px, 5),
        "median_view_error_px": round(float(np.median(errors)), 5),
        "worst_view": {"name": r.worst_view.name, "error_px": round(r.worst_view.error_px, 5)},
        "camera": {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "distortion_model": c.distortion_model,
                   "D": [float(x) for x in c.D], "hfov_deg": round(c.hfov_deg, 3), "vfov_deg": round(c.vfov_deg, 3),
                   # 1-sigma of each intrinsic (OpenCV's stdDeviationsIntrinsics; null for fisheye): vps_node's
                   # covariance reads fx fy cx cy from here (its calibration_report parameter)
                   "std": None if r.intrinsics_std is None else
                   {k: float(v) if math.isfinite(v) else None for k, v in r.intrinsics_std.items()}},
        "views": [_view_dict(v) for v in r.views],
        "coverage": {
            **{p.name: {"lo": round(p.lo, 4), "hi": round(p.hi, 4), "progress": round(p.progress, 4)}
               for p in progress},
            "good_enough": good,
            "image_corners": {k: round(f, 4) for k, f in corner_coverage_of(r).items()},
            "tilt_deg": _stats([v.tilt_deg for v in r.used_views]),
            "distance_m": _stats([v.distance_m for v in r.used_views]),
        },
        "warnings": [w.to_dict() for w in run.warnings],
        "files": {k: str(p) for k, p in (files or {}).items()},
    }


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, dtype=float)
    return {"min": round(float(a.min()), 4), "median": round(float(np.median(a)), 4), "max": round(float(a.max()), 4)}


# ---- pictures ------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    """Lay out ``fig``, write it to ``path`` (its folder made) and close it."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_coverage(result: CalibrationResult, path: Path, thresholds: CheckThresholds | None = None) -> Path:
    th = thresholds or CheckThresholds()
    plt = _plt()
    from matplotlib.patches import Rectangle

    w, h = result.image_size
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    ax = axes[0, 0]
    mask = board_mask(result)
    im = ax.imshow(mask, extent=(0, w, h, 0), cmap="Greens", vmin=0, vmax=max(1, int(mask.max())))
    fig.colorbar(im, ax=ax, label="views covering", fraction=0.04)
    cmap = plt.get_cmap("viridis")
    for v in result.views:
        q = outside_corners(v.detection.corners, v.detection.pattern_size)
        q = np.vstack([q, q[:1]])
        if v.used:
            ax.plot(q[:, 0], q[:, 1], "-", lw=1.0, color=cmap(min(v.tilt_deg, 60.0) / 60.0))
        else:
            ax.plot(q[:, 0], q[:, 1], "--", lw=1.2, color="red")
    corners = corner_coverage_of(result, th.corner_box_fraction)
    bw, bh = w * th.corner_box_fraction, h * th.corner_box_fraction
    origins = {"top-left": (0, 0), "top-right": (w - bw, 0), "bottom-right": (w - bw, h - bh),
               "bottom-left": (0, h - bh)}
    for k, (x0, y0) in origins.items():
        bad = corners[k] < th.corner_min_covered
        ax.add_patch(Rectangle((x0, y0), bw, bh, fill=False, ls=":", lw=1.5, color="red" if bad else "gray"))
        ax.text(x0 + bw / 2, y0 + bh / 2, f"{corners[k] * 100:.0f}%", ha="center", va="center", fontsize=8,
                color="red" if bad else "gray")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    ax.set_title("Board outlines in the frame (colour = tilt 0-60 deg, red dashed = rejected)")

    ax = axes[0, 1]
    progress, good = coverage_progress([v.params for v in result.used_views])
    for i, p in enumerate(progress):
        ax.barh(i, 1.0, color="#eeeeee")
        ax.barh(i, p.progress, color="tab:green" if p.progress >= 1 else "tab:orange")
        ax.text(1.02, i, f"{p.progress * 100:.0f} %  (range {p.lo:.2f}-{p.hi:.2f})", va="center", fontsize=9)
    ax.set_yticks(range(len(progress)), [p.name for p in progress])
    ax.set_xlim(0, 1.6)
    ax.invert_yaxis()
    ax.set_title("ROS camera_calibration coverage" + (" - good enough" if good else " - not yet good enough"))

    ax = axes[1, 0]
    tilts = [v.tilt_deg for v in result.used_views]
    ax.axvspan(0, th.fronto_tilt_deg, color="tab:blue", alpha=0.12, label="fronto-parallel")
    ax.axvspan(th.steep_tilt_deg, 90, color="tab:red", alpha=0.12, label="steep")
    ax.hist(tilts, bins=np.arange(0, 91, 5), color="tab:purple", edgecolor="white")
    ax.set_xlim(0, 90)
    ax.set_xlabel("board tilt from fronto-parallel (deg)")
    ax.set_ylabel("views")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Tilts")

    ax = axes[1, 1]
    d = [v.distance_m for v in result.used_views]
    s = [v.params.size for v in result.used_views]
    ax.scatter(d, s, c=tilts, cmap="viridis", vmin=0, vmax=60)
    ax.axhline(th.min_board_size, color="red", ls=":", lw=1, label=f"Size {th.min_board_size:g}")
    ax.set_xlabel("distance to board centre (m)")
    ax.set_ylabel("Size = sqrt(board area / image area)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Distances and sizes")
    fig.suptitle(f"Calibration coverage: {len(result.used_views)} views, {w}x{h}")
    return _save(plt, fig, path)


def plot_errors(result: CalibrationResult, path: Path) -> Path:
    plt = _plt()
    views = result.views
    errs = [v.error_px for v in views]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.35 * len(views) + 2), 4))
    colours = ["tab:blue" if v.used else "tab:red" for v in views]
    ax.bar(range(len(views)), errs, color=colours)
    med = float(np.median([v.error_px for v in result.used_views]))
    ax.axhline(result.rms_px, color="black", lw=1, label=f"overall RMS {result.rms_px:.3f} px")
    ax.axhline(med, color="gray", ls="--", lw=1, label=f"median {med:.3f} px")
    if result.config.reject_outliers:
        thr = max(result.config.outlier_factor * med, result.config.outlier_min_px)
        ax.axhline(thr, color="red", ls=":", lw=1, label=f"rejection threshold {thr:.2f} px")
    ax.set_xticks(range(len(views)), [v.name for v in views], rotation=70, fontsize=7)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title("Reprojection error per image (red = rejected as an outlier)")
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def undistort_image(result: CalibrationResult, image: np.ndarray) -> np.ndarray:
    """``image`` undistorted with the calibrated model onto its ``P`` (the rectified view)."""
    cam = result.camera
    size = (cam.width, cam.height)
    newK = cam.P[:, :3]
    if cam.is_fisheye:
        m1, m2 = cv2.fisheye.initUndistortRectifyMap(cam.K, cam.D.reshape(4, 1), np.eye(3), newK, size,
                                                     cv2.CV_32FC1)
    else:
        m1, m2 = cv2.initUndistortRectifyMap(cam.K, cam.dist_coeffs, np.eye(3), newK, size, cv2.CV_32FC1)
    return cv2.remap(image, m1, m2, cv2.INTER_LINEAR)


def sample_view(result: CalibrationResult) -> ViewResult:
    """The used view whose board lies farthest from the image centre (distortion shows most)."""
    w, h = result.image_size
    centre = np.array([w / 2.0, h / 2.0])
    return max(result.used_views, key=lambda v: float(np.linalg.norm(v.detection.corners.mean(axis=0) - centre)))


def save_undistorted(result: CalibrationResult, name: str, image: np.ndarray, path: Path) -> Path:
    img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    und = undistort_image(result, img)
    for im, label in ((img, f"original: {name}"), (und, "undistorted")):
        cv2.putText(im, label, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 255), 2, cv2.LINE_AA)
    both = np.hstack([img, np.full((img.shape[0], 8, 3), 255, np.uint8), und])
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), both):
        raise OSError(f"cannot write {path}")
    return path


def write_outputs(run: CalibrationRun, yaml_path: str | Path, plots: bool = True) -> dict[str, Path]:
    """Write the YAML, the JSON report and (``plots``) the PNGs; returns their paths."""
    paths = output_paths(yaml_path)
    r = run.result
    r.camera.save(paths["camera_info"], comments=yaml_comments(run))
    written = {"camera_info": paths["camera_info"], "report": paths["report"]}
    if plots:
        written["coverage_png"] = plot_coverage(r, paths["coverage_png"])
        written["errors_png"] = plot_errors(r, paths["errors_png"])
        v = sample_view(r)
        image = run.collector.images.get(v.name)
        if image is not None:
            written["undistorted_png"] = save_undistorted(r, v.name, image.copy(), paths["undistorted_png"])
    report = build_report(run, written)
    paths["report"].write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    return written


def read_intrinsics_std(report_path: str | Path) -> tuple[float, float, float, float]:
    """The 1-sigma of fx, fy, cx, cy (px) from a calibrate_camera report (``camera.std``).

    Raises ValueError with one readable line when the file is missing, is not such a report, or
    carries no uncertainty (a fisheye calibration, a report from before it was written)."""
    path = Path(report_path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read calibration report {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ValueError(f"calibration report {path} is not JSON: {exc}") from None
    std = data.get("camera", {}).get("std") if isinstance(data, dict) and isinstance(data.get("camera"), dict) \
        else None
    if not isinstance(std, dict):
        raise ValueError(f"calibration report {path} has no camera.std (the intrinsics' 1-sigma); "
                         "recalibrate with calibrate_camera (pinhole model)")
    try:
        out = tuple(float(std[k]) for k in ("fx", "fy", "cx", "cy"))
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"calibration report {path}: camera.std needs numbers fx, fy, cx, cy") from None
    if not all(math.isfinite(x) and x >= 0 for x in out):
        raise ValueError(f"calibration report {path}: camera.std fx, fy, cx, cy must be finite and >= 0, got {out}")
    return out  # type: ignore[return-value]
