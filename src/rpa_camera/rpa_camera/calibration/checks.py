"""The thesis's lessons about calibration sets, as automatic warnings with advice.

Thesis 6.2 / 6.3.1: 20 views at random distances and orientations gave 2-8 % VPS
error; 5 mostly steep orientations per 20 cm step gave about 30 %; mostly
fronto-parallel views at 50 cm steps gave 13-20 % near and 3-6 % far. Each check
below names one way a set goes wrong, measured on the views actually used:

- ``few_views``: fewer than 10 usable views;
- ``fronto_parallel``: nearly all (>= 80 %) views within 15 degrees of fronto-parallel,
  so focal length and distance cannot be told apart;
- ``steep``: nearly all views tilted more than 50 degrees, where corners are
  foreshortened and localised poorly;
- ``same_distance``: the farthest view is less than 1.5 times the nearest;
- ``corners_uncovered``: an image corner (a box of 20 % of the width and height)
  that board outlines covered less than 25 % of, so the distortion there is
  extrapolated;
- ``small_board``: the board never fills more than 30 % of the image's side
  (ROS Size < 0.3);
- ``coverage``: ROS camera_calibration's X / Y / Size / Skew bars not all full;
- ``poorly_constrained``: the calibration's own 1-sigma uncertainty of the focal length
  above 1 % or of the principal point above 1 % of the image width (the set does not
  pin the intrinsics down, whatever its RMS says);
- ``high_rms``: an overall reprojection error above 1 px.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rpa_camera.calibration.coverage import corner_coverage, coverage_mask, coverage_progress, outside_corners
from rpa_camera.calibration.solve import CalibrationResult


@dataclass(frozen=True)
class CheckThresholds:
    min_views: int = 10
    nearly_all: float = 0.8
    fronto_tilt_deg: float = 15.0
    steep_tilt_deg: float = 50.0
    min_distance_ratio: float = 1.5
    corner_box_fraction: float = 0.2
    corner_min_covered: float = 0.25
    min_board_size: float = 0.3
    max_rms_px: float = 1.0
    max_focal_std_pct: float = 1.0
    max_centre_std_frac: float = 0.01


@dataclass(frozen=True)
class CalibrationWarning:
    code: str
    message: str
    advice: str

    def to_dict(self) -> dict[str, str]:
        return asdict(self)

    def __str__(self) -> str:
        return f"[{self.code}] {self.message}. {self.advice}"


def check_calibration(result: CalibrationResult, thresholds: CheckThresholds | None = None) -> list[CalibrationWarning]:
    th = thresholds or CheckThresholds()
    views = result.used_views
    n = len(views)
    out: list[CalibrationWarning] = []
    if n < th.min_views:
        out.append(CalibrationWarning(
            "few_views", f"only {n} usable view(s) (at least {th.min_views} recommended)",
            "Add views: about 20, at varied distances, positions and tilts (the thesis's best set had 20)."))

    tilts = np.array([v.tilt_deg for v in views])
    fronto = float(np.mean(tilts < th.fronto_tilt_deg))
    steep = float(np.mean(tilts > th.steep_tilt_deg))
    if fronto >= th.nearly_all:
        out.append(CalibrationWarning(
            "fronto_parallel",
            f"{fronto * 100:.0f} % of the views are within {th.fronto_tilt_deg:g} deg of fronto-parallel "
            f"(median tilt {np.median(tilts):.0f} deg)",
            "Tilt the board 20-45 deg about both its axes in many views: without tilt the focal length "
            "and the distance trade off (the thesis's mostly fronto-parallel set gave 13-20 % error near)."))
    if steep >= th.nearly_all:
        out.append(CalibrationWarning(
            "steep",
            f"{steep * 100:.0f} % of the views are tilted more than {th.steep_tilt_deg:g} deg "
            f"(median tilt {np.median(tilts):.0f} deg)",
            "Mix in views nearer fronto-parallel (tilts of 10-45 deg): at steep angles the corners are "
            "foreshortened and localised poorly (the thesis's mostly steep set gave about 30 % error)."))

    dists = np.array([v.distance_m for v in views])
    if n >= 2 and dists.min() > 0 and dists.max() / dists.min() < th.min_distance_ratio:
        out.append(CalibrationWarning(
            "same_distance",
            f"all views are at about the same distance ({dists.min():.2f}-{dists.max():.2f} m: "
            f"the farthest is only {dists.max() / dists.min():.3g} times the nearest, "
            f"want >= {th.min_distance_ratio:g})",
            "Take views from close (the board filling most of the frame) to the far end of the range "
            "you will fly at; randomised distances gave the thesis its best set (2-8 % error)."))

    corners = corner_coverage_of(result, th.corner_box_fraction)
    bare = [k for k, f in corners.items() if f < th.corner_min_covered]
    if bare:
        out.append(CalibrationWarning(
            "corners_uncovered",
            f"the board never covered the {', '.join(bare)} image corner(s) "
            f"(coverage of the corner boxes: {', '.join(f'{k} {corners[k] * 100:.0f} %' for k in bare)})",
            "Move the board into each image corner in a few views: the lens distortion is strongest "
            "there and is otherwise extrapolated."))

    sizes = np.array([v.params.size for v in views])
    if sizes.max() < th.min_board_size:
        out.append(CalibrationWarning(
            "small_board",
            f"the board is small in every view (largest Size {sizes.max():.2f}, i.e. "
            f"{sizes.max() ** 2 * 100:.0f} % of the image area; want >= {th.min_board_size:g})",
            "Bring the board closer or use a larger board, so that some views fill a third of the frame "
            "or more: a small board constrains the focal length and the distortion weakly."))

    progress, good = coverage_progress([v.params for v in views])
    if not good:
        short = [p for p in progress if p.progress < 1.0]
        hints = {"X": "move the board left and right across the whole frame",
                 "Y": "move the board up and down across the whole frame",
                 "Size": "bring the board closer so that it fills more of the frame",
                 "Skew": "tilt the board more"}
        out.append(CalibrationWarning(
            "coverage",
            "ROS coverage not complete: " + ", ".join(f"{p.name} {p.progress * 100:.0f} %" for p in short),
            "; ".join(hints[p.name] for p in short).capitalize() + "."))

    std = result.intrinsics_std
    if std:
        cam = result.camera
        f_pct = 100.0 * max(std["fx"] / cam.fx, std["fy"] / cam.fy)
        c_px = max(std["cx"], std["cy"])
        if f_pct > th.max_focal_std_pct or c_px > th.max_centre_std_frac * cam.width:
            out.append(CalibrationWarning(
                "poorly_constrained",
                f"the intrinsics are poorly determined by this set: focal length +-{f_pct:.2f} %, "
                f"principal point +-{c_px:.1f} px (1 sigma)",
                "Add views that are tilted, near and far, and reach the image edges; with a set like this "
                "the focal length can be far off even when the RMS error looks small."))

    if result.rms_px > th.max_rms_px:
        worst = result.worst_view
        out.append(CalibrationWarning(
            "high_rms", f"overall reprojection error {result.rms_px:.2f} px > {th.max_rms_px:g} px "
            f"(worst view {worst.name}: {worst.error_px:.2f} px)",
            "Check the worst views for motion blur or glare, and the board for bending or a bad print."))
    return out


def board_mask(result: CalibrationResult, scale: float = 0.25) -> np.ndarray:
    """How many used views' board outlines cover each cell of a ``scale`` x image grid."""
    quads = [outside_corners(v.detection.corners, v.detection.pattern_size) for v in result.used_views]
    return coverage_mask(quads, result.image_size, scale)


def corner_coverage_of(result: CalibrationResult, box_fraction: float = 0.2) -> dict[str, float]:
    """Covered fraction of each image-corner box over the used views."""
    return corner_coverage(board_mask(result), box_fraction)
