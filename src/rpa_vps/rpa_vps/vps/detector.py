"""Chessboard corner detection with tracking, bounded in cost when the target is absent.

Search order for one frame (the first that finds the board wins):

1. ``roi``: a window around where the track predicts the corners, resampled so a square
   spans about ``target_square_px`` pixels (shrunk when the board is near and large,
   enlarged up to 2x when it is far and small), with the full classic detector.
2. Fast rejection on the frame downscaled to ``search_width_px``: a chessboard's inner
   corners are strong *saddle points* of the intensity (``Ixy^2 - Ixx Iyy`` large), and a
   frame with fewer such points than the board has corners cannot hold it. That costs
   about a millisecond, also on a cluttered frame where ``CALIB_CB_FAST_CHECK`` alone
   lets the classic detector run for tens of milliseconds.
3. ``guided``: when the saddle points are compact (no strong clutter elsewhere), the
   classic detector runs only on their bounding box, resampled like the ROI.
4. ``downscaled``: the classic detector with ``CALIB_CB_FAST_CHECK`` on the downscaled frame.
5. ``full``: the classic detector at full resolution, for boards too small or blurred for
   the downscaled searches, when the frame still has at least half as many saddle points
   as the board has corners (``CALIB_CB_FAST_CHECK`` misses boards of about 10 px squares,
   so it is not used here). Its cost has no upper bound on a cluttered frame, so it runs
   at most every ``full_every`` frames and is rationed so that its cost averages below
   ``full_budget_ms`` per frame.

The saddle threshold is lowered for dim, low-contrast frames (it scales with the square
of the frame's max - min range below 200 DN), because the saddle strength does.

The corners are then refined with ``cornerSubPix`` at the full resolution (or in the
enlarged window when the ROI was upsampled), with a half-window of 0.45 squares (at most
``subpix_max_half_win``): a window shorter than a motion blur walks the corner along the
blur, one that reaches the next corner is pulled by it. A grid whose corners are out of
line (:func:`grid_is_regular`) is refused; when only the refinement broke it, the
unrefined corners are kept.

Corner order: ``findChessboardCorners`` returns the corners row-major, but for a board
whose colouring is symmetric under a half turn (``inner_cols + inner_rows`` even, e.g.
the thesis's 7 x 5) it may return them reversed, which would turn the pose by 180 deg.
:func:`orient_corners` fixes the order: by the track's prediction when there is one, by
the colour of the corner squares when the board is not symmetric, else by the
convention that the first corner is the one nearer the image's top-left.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from rpa_vps.target import ChessboardTarget

_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


@dataclass(frozen=True)
class DetectorConfig:
    search_width_px: int = 640
    """Width of the downscaled whole-frame search (0 disables it)."""
    target_square_px: float = 16.0
    """The ROI is resampled so one square spans about this many pixels."""
    roi_margin: float = 0.5
    """Margin added on each side of the predicted corner box, as a fraction of its size."""
    roi_min_margin_px: float = 32.0
    saddle_threshold: float = 400.0
    """Saddle strength (``Ixy^2 - Ixx Iyy`` of the blurred, downscaled 8-bit image) of a corner candidate."""
    full_every: int = 3
    """While the board is not found otherwise, the full-resolution search runs on every n-th frame."""
    full_budget_ms: float = 3.0
    """... and no more often than keeps its average cost per frame below this."""
    subpix: bool = True
    subpix_max_half_win: int = 8


@dataclass
class Detection:
    corners: np.ndarray
    """(N, 2) float64 corner pixels in the full-resolution (distorted) image, target order."""
    path: str
    """"roi", "downscaled" or "full"."""
    square_px: float


class ChessboardDetector:
    """Stateful detector (it rations the expensive full-frame search); one per image stream."""

    def __init__(self, target: ChessboardTarget, config: DetectorConfig = DetectorConfig()) -> None:
        self.target = target
        self.config = config
        self._since_full = 10**9
        self._full_wait = 0
        self.last_timing_ms: dict[str, float] = {}
        self.last_candidates = 0

    def detect(self, gray: np.ndarray, predicted: np.ndarray | None = None) -> Detection | None:
        """Find the board in the 8-bit ``gray`` image; ``predicted`` (N, 2): where the track expects it."""
        cfg = self.config
        self.last_timing_ms = timing = {}
        h, w = gray.shape[:2]
        if predicted is not None:
            t0 = time.perf_counter()
            p = np.asarray(predicted, dtype=np.float64).reshape(-1, 2)
            det = self._detect_window(gray, p.min(axis=0), p.max(axis=0), square_size_px(p, self.target), "roi")
            timing["roi"] = (time.perf_counter() - t0) * 1e3
            if det is not None:
                return det
        t0 = time.perf_counter()
        scale = cfg.search_width_px / w if cfg.search_width_px and cfg.search_width_px < w else 1.0
        small = cv2.resize(gray, (round(w * scale), max(1, round(h * scale))), interpolation=cv2.INTER_AREA) \
            if scale < 1.0 else gray
        lo_dn, hi_dn, _, _ = cv2.minMaxLoc(small)
        threshold = cfg.saddle_threshold * float(np.clip(((hi_dn - lo_dn) / 200.0) ** 2, 0.05, 1.0))  # dim frames
        peaks = saddle_points(small, threshold)
        timing["saddle"] = (time.perf_counter() - t0) * 1e3
        self.last_candidates = len(peaks)
        if len(peaks) >= self.target.n_corners:
            t0 = time.perf_counter()
            full = (peaks + 0.5) / scale - 0.5
            lo, hi = full.min(axis=0), full.max(axis=0)
            box_area = float(np.prod(hi - lo + 1.0))
            det = None
            if box_area < 0.25 * w * h:
                cells = (self.target.inner_cols + 1) * (self.target.inner_rows + 1)
                det = self._detect_window(gray, lo, hi, math.sqrt(box_area / cells), "guided")
            timing["guided"] = (time.perf_counter() - t0) * 1e3
            if det is not None:
                return det
            t0 = time.perf_counter()
            ok, c = cv2.findChessboardCorners(small, self.target.pattern_size, flags=_FLAGS | cv2.CALIB_CB_FAST_CHECK)
            timing["downscaled"] = (time.perf_counter() - t0) * 1e3
            if ok:
                det = self._finish(gray, (c.reshape(-1, 2).astype(np.float64) + 0.5) / scale - 0.5, "downscaled")
                if det is not None:
                    return det
        self._since_full += 1
        if len(peaks) >= self.target.n_corners // 2 and self._since_full >= max(cfg.full_every, self._full_wait):
            t0 = time.perf_counter()
            ok, c = cv2.findChessboardCorners(gray, self.target.pattern_size, flags=_FLAGS)
            dt = (time.perf_counter() - t0) * 1e3
            timing["full"] = dt
            self._since_full = 0
            self._full_wait = math.ceil(dt / cfg.full_budget_ms) if cfg.full_budget_ms > 0 else 0
            if ok:
                return self._finish(gray, c.reshape(-1, 2).astype(np.float64), "full")
        return None

    # ---- internals ------------------------------------------------------------------------------
    def _detect_window(self, gray: np.ndarray, lo: np.ndarray, hi: np.ndarray, sq: float,
                       path: str) -> Detection | None:
        """The classic detector on the box ``lo``..``hi`` of inner corners (squares of ``sq`` px), resampled."""
        cfg = self.config
        h, w = gray.shape[:2]
        # the outer squares lie one square beyond the inner corners, plus the margin
        m = np.maximum(cfg.roi_min_margin_px, cfg.roi_margin * (hi - lo)) + 1.5 * sq
        x0, y0 = np.floor(np.maximum(lo - m, 0)).astype(int)
        x1, y1 = np.ceil(np.minimum(hi + m, [w - 1, h - 1])).astype(int)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        crop = gray[y0:y1 + 1, x0:x1 + 1]
        a = float(np.clip(cfg.target_square_px / max(sq, 1e-3), 0.2, 2.0))
        if abs(a - 1.0) > 0.1:
            crop_s = cv2.resize(crop, None, fx=a, fy=a, interpolation=cv2.INTER_AREA if a < 1 else cv2.INTER_CUBIC)
        else:
            crop_s, a = crop, 1.0
        ok, c = cv2.findChessboardCorners(crop_s, self.target.pattern_size, flags=_FLAGS)
        if not ok:
            return None
        c = c.reshape(-1, 2).astype(np.float64)
        if a > 1.0 and cfg.subpix:  # refine in the enlarged window, where the corner is better sampled
            refined = _subpix(crop_s, c, square_size_px(c, self.target), cfg.subpix_max_half_win)
            if grid_is_regular(refined, self.target) or not grid_is_regular(c, self.target):
                c = refined
            c = (c + 0.5) / a - 0.5 + [x0, y0]
            return Detection(c, path, square_size_px(c, self.target)) if grid_is_regular(c, self.target) else None
        c = (c + 0.5) / a - 0.5 + [x0, y0]
        return self._finish(gray, c, path)

    def _finish(self, gray: np.ndarray, c: np.ndarray, path: str) -> Detection | None:
        sq = square_size_px(c, self.target)
        if self.config.subpix:
            refined = _subpix(gray, c, sq, self.config.subpix_max_half_win)
            if grid_is_regular(refined, self.target) or not grid_is_regular(c, self.target):
                c = refined  # else cornerSubPix broke a good grid (it can, on strong motion blur): keep it
        return Detection(c, path, sq) if grid_is_regular(c, self.target) else None


def saddle_points(gray: np.ndarray, threshold: float) -> np.ndarray:
    """(K, 2) pixel positions of the local maxima of the saddle strength above ``threshold``.

    ``Ixy^2 - Ixx Iyy`` (second derivatives of the image blurred with sigma 1) is large and
    positive at the X-shaped junction of four squares and small on smooth clutter, edges
    and blobs.
    """
    f = cv2.GaussianBlur(gray.astype(np.float32), (5, 5), 1.0)
    ixx = cv2.Sobel(f, cv2.CV_32F, 2, 0, ksize=3)
    iyy = cv2.Sobel(f, cv2.CV_32F, 0, 2, ksize=3)
    ixy = cv2.Sobel(f, cv2.CV_32F, 1, 1, ksize=3)
    s = ixy * ixy - ixx * iyy
    peaks = (s > threshold) & (s >= cv2.dilate(s, _NMS_KERNEL))
    ys, xs = np.nonzero(peaks)
    return np.column_stack([xs, ys]).astype(np.float64)


_NMS_KERNEL = np.ones((5, 5), np.uint8)


def _subpix(gray: np.ndarray, c: np.ndarray, square_px: float, max_half: int) -> np.ndarray:
    half = int(np.clip(round(0.45 * square_px), 2, max_half))
    pts = np.ascontiguousarray(c, dtype=np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return pts.reshape(-1, 2).astype(np.float64)


def square_size_px(corners: np.ndarray, target: ChessboardTarget) -> float:
    """Median distance between neighbouring corners along rows and columns (pixels)."""
    g = np.asarray(corners, dtype=np.float64).reshape(target.inner_rows, target.inner_cols, 2)
    d = np.concatenate([np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(),
                        np.linalg.norm(np.diff(g, axis=0), axis=2).ravel()])
    return float(np.median(d))


def grid_is_regular(corners: np.ndarray, target: ChessboardTarget, tolerance: float = 0.3) -> bool:
    """False when a corner is out of line with its row or column neighbours.

    The classic detector occasionally returns a full set in which a few corners sit one
    square off (seen on cropped, JPEG-compressed views). Under perspective and lens
    distortion a corner still lies close to the midpoint of its two neighbours, so any
    second difference above ``tolerance`` times the square size marks a broken grid.
    """
    g = np.asarray(corners, dtype=np.float64).reshape(target.inner_rows, target.inner_cols, 2)
    sq = square_size_px(g, target)
    d2 = [np.linalg.norm(g[:, 2:] - 2 * g[:, 1:-1] + g[:, :-2], axis=2).ravel(),
          np.linalg.norm(g[2:] - 2 * g[1:-1] + g[:-2], axis=2).ravel()]
    worst = max((float(d.max()) for d in d2 if d.size), default=0.0)
    return worst <= tolerance * sq


def is_half_turn_symmetric(target: ChessboardTarget) -> bool:
    """True when the colouring looks the same after a half turn, so the corner order is ambiguous."""
    return (target.inner_cols + target.inner_rows) % 2 == 0


def orient_corners(corners: np.ndarray, target: ChessboardTarget, gray: np.ndarray | None = None,
                   predicted: np.ndarray | None = None) -> np.ndarray:
    """Return the corners in the target's order (see the module docstring)."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    rev = c[::-1]
    if predicted is not None:
        p = np.asarray(predicted, dtype=np.float64).reshape(-1, 2)
        return c if np.sum((c - p) ** 2) <= np.sum((rev - p) ** 2) else rev
    if not is_half_turn_symmetric(target) and gray is not None:
        score = _colour_order_score(c, target, gray)
        if math.isfinite(score) and score != 0.0:
            return c if score > 0 else rev
    return c if float(np.dot(c[-1] - c[0], (1.0, 1.0))) >= 0.0 else rev


def _colour_order_score(c: np.ndarray, target: ChessboardTarget, gray: np.ndarray) -> float:
    """Positive when ``c`` is in the target's order, negative when reversed (asymmetric boards).

    In the target's order the cell (-1, -1) beside the first corner is black and its
    neighbour (0, -1) white; past the last corner the cell (cols-1, rows-1) is white and
    (cols-2, rows-1) black. Samples are taken 0.3 squares from the corners, so that
    printed boards whose outer squares are cut narrow (as OpenCV's own) still work.
    """
    s = target.square_size_m
    H, _ = cv2.findHomography(target.object_points[:, :2], c)
    if H is None:
        return math.nan
    lx, ly = (target.inner_cols - 1) * s, (target.inner_rows - 1) * s
    o = 0.3 * s
    pts = np.array([[-o, -o], [o, -o], [lx + o, ly + o], [lx - o, ly + o]])
    img = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), H).reshape(-1, 2)
    h, w = gray.shape[:2]
    r = max(0, int(0.08 * square_size_px(c, target)))
    vals = []
    for x, y in img:
        xi, yi = round(float(x)), round(float(y))
        if not (r <= xi < w - r and r <= yi < h - r):
            return math.nan
        vals.append(float(gray[yi - r:yi + r + 1, xi - r:xi + r + 1].mean()))
    first_black, first_white, last_white, last_black = vals
    return (first_white - first_black) + (last_white - last_black)
