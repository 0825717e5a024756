"""Coverage of a calibration set, the way ROS ``camera_calibration`` measures it.

Each view is described by four numbers in [0, 1] (``calibrator.py``'s
``get_parameters``):

- **X**, **Y**: where the board's centre is in the frame, after shrinking the frame on
  each side by half the board's size (so a large board is not penalised);
- **Size**: sqrt(board area / image area), the board's outline being the quadrilateral
  of its four outer corners;
- **Skew**: how far the outline's angle at the upper-right corner is from 90 degrees,
  scaled by 2 and clipped at 1.

The set's progress on each parameter is (max - min) / range with the ranges
0.7, 0.7, 0.4, 0.5 (the minimum of Size and Skew counted as 0, so only large boards
and strong skews score), and the set is "good enough" when every bar is full or 40
views are stored. A new view is worth keeping only when its parameters differ from
every stored view's by more than 0.2 (sum of absolute differences):
:class:`SampleSelector` (``is_good_sample``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

PARAM_NAMES = ("X", "Y", "Size", "Skew")
PARAM_RANGES = (0.7, 0.7, 0.4, 0.5)
GOOD_ENOUGH_VIEWS = 40
MIN_PARAM_DISTANCE = 0.2


@dataclass(frozen=True)
class ViewParams:
    x: float
    y: float
    size: float
    skew: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.size, self.skew)

    def distance(self, other: ViewParams) -> float:
        return float(sum(abs(a - b) for a, b in zip(self.as_tuple(), other.as_tuple(), strict=True)))


@dataclass(frozen=True)
class ParamProgress:
    name: str
    lo: float
    hi: float
    progress: float  # 0..1


def outside_corners(corners: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray:
    """The four outer corners (4, 2): first, end of the first row, last, start of the last row."""
    cols, _rows = pattern_size
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    return np.array([c[0], c[cols - 1], c[-1], c[-cols]])


def quad_area(quad: np.ndarray) -> float:
    """Area of a quadrilateral (ul, ur, dr, dl) as |p x q| / 2 of its diagonals."""
    ul, ur, dr, dl = quad
    p, q = dr - ul, dl - ur
    return abs(float(p[0] * q[1] - p[1] * q[0])) / 2.0


def quad_skew(quad: np.ndarray) -> float:
    ul, ur, dr, _ = quad
    ab, cb = ul - ur, dr - ur
    cosang = float(np.dot(ab, cb) / (np.linalg.norm(ab) * np.linalg.norm(cb)))
    angle = math.acos(max(-1.0, min(1.0, cosang)))
    return min(1.0, 2.0 * abs(math.pi / 2.0 - angle))


def view_params(corners: np.ndarray, pattern_size: tuple[int, int], image_size: tuple[int, int]) -> ViewParams:
    width, height = image_size
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    quad = outside_corners(pts, pattern_size)
    area = quad_area(quad)
    border = math.sqrt(area)
    mx, my = pts.mean(axis=0)
    p_x = min(1.0, max(0.0, (mx - border / 2.0) / (width - border))) if width > border else 0.5
    p_y = min(1.0, max(0.0, (my - border / 2.0) / (height - border))) if height > border else 0.5
    p_size = math.sqrt(area / (width * height))
    return ViewParams(float(p_x), float(p_y), float(p_size), float(quad_skew(quad)))


def coverage_progress(params: Sequence[ViewParams]) -> tuple[list[ParamProgress], bool]:
    """Per-parameter (lo, hi, progress) and whether the set is good enough (ROS rules)."""
    if not params:
        return [ParamProgress(n, 0.0, 0.0, 0.0) for n in PARAM_NAMES], False
    arr = np.array([p.as_tuple() for p in params])
    lo = arr.min(axis=0)
    hi = arr.max(axis=0)
    lo[2] = lo[3] = 0.0  # don't reward small size or skew
    out = [ParamProgress(n, float(a), float(b), float(min((b - a) / r, 1.0)))
           for n, a, b, r in zip(PARAM_NAMES, lo, hi, PARAM_RANGES, strict=True)]
    good = len(params) >= GOOD_ENOUGH_VIEWS or all(p.progress >= 1.0 for p in out)
    return out, good


def format_progress(progress: Sequence[ParamProgress], width: int = 10) -> str:
    """``X [#####-----] 50%  Y [...]`` on one line."""
    parts = []
    for p in progress:
        n = round(p.progress * width)
        parts.append(f"{p.name} [{'#' * n}{'-' * (width - n)}] {p.progress * 100:3.0f}%")
    return "  ".join(parts)


@dataclass
class SampleSelector:
    """Keep a view only when it adds coverage (ROS ``is_good_sample``).

    ``max_speed_px``: when > 0, also refuse a view whose corners moved more than this
    (mean, pixels) since the previous frame: a moving board is motion-blurred.
    """

    min_distance: float = MIN_PARAM_DISTANCE
    max_speed_px: float = 0.0
    kept: list[ViewParams] = field(default_factory=list)
    _last_corners: np.ndarray | None = field(default=None, repr=False)

    def consider(self, params: ViewParams, corners: np.ndarray | None = None) -> bool:
        last, self._last_corners = self._last_corners, None if corners is None else np.asarray(corners)
        if self.kept and min(params.distance(k) for k in self.kept) <= self.min_distance:
            return False
        if self.max_speed_px > 0 and corners is not None:
            if last is None or last.shape != np.shape(corners):
                return False
            speed = float(np.mean(np.linalg.norm(np.asarray(corners) - last, axis=-1)))
            if speed > self.max_speed_px:
                return False
        self.kept.append(params)
        return True

    def progress(self) -> tuple[list[ParamProgress], bool]:
        return coverage_progress(self.kept)


def coverage_mask(quads: Sequence[np.ndarray], image_size: tuple[int, int], scale: float = 0.25) -> np.ndarray:
    """How many board outlines cover each pixel, on a grid ``scale`` times the image size."""
    width, height = image_size
    w, h = max(1, round(width * scale)), max(1, round(height * scale))
    acc = np.zeros((h, w), np.uint16)
    one = np.zeros((h, w), np.uint8)
    for q in quads:
        one[:] = 0
        poly = np.round(np.asarray(q, dtype=np.float64) * scale * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillConvexPoly(one, poly, 1, lineType=cv2.LINE_8, shift=4)
        acc += one
    return acc


def corner_coverage(mask: np.ndarray, box_fraction: float = 0.2) -> dict[str, float]:
    """Fraction of each image-corner box (``box_fraction`` of width and height) that
    some board outline covered."""
    h, w = mask.shape
    bw, bh = max(1, round(w * box_fraction)), max(1, round(h * box_fraction))
    covered = mask > 0
    boxes = {
        "top-left": covered[:bh, :bw],
        "top-right": covered[:bh, w - bw:],
        "bottom-right": covered[h - bh:, w - bw:],
        "bottom-left": covered[h - bh:, :bw],
    }
    return {k: float(v.mean()) for k, v in boxes.items()}
