"""Chessboard corner detection with tracking, bounded in cost on every frame.

``findChessboardCorners`` cannot be interrupted and its cost grows with the texture it
is given: on a 1080p frame of random noise it runs for tens of seconds, on 640 x 360 of
dense texture still 100-400 ms. So the budget comes from bounding its input: it only
ever sees windows of at most ``max_window_px`` pixels, or the whole frame downscaled to
``search_width_px`` when that frame is nearly free of clutter, and all the pixels it is given in
one frame are bounded by ``budget_px``. The budget is work (pixels searched), never time: a
slow core (a Pi 4 is 3-4x slower than this x86) or a busy companion computer finds the same
boards as a quiet fast one, only later (how late a pose may be is the newest-frame policy's
job; ``cpu_time_scale`` is the test seam that shows it). Search order for one frame (the first
that finds the board wins):

1. ``roi``: a window around where the track predicts the corners, resampled so a square
   spans about ``target_square_px`` pixels (shrunk when the board is near and large,
   enlarged up to 2x when it is far and small), with the full classic detector.
2. Fast rejection on the frame downscaled to ``search_width_px``: a chessboard's inner
   corners are strong *saddle points* of the intensity (``Ixy^2 - Ixx Iyy`` large), and a
   frame with fewer such points than the board has corners cannot hold it (about a
   millisecond). With fewer, the saddle points are taken once more at full resolution (a far
   board's 6 px squares merge at half size; about 4 ms more at 720p), and only then is the frame
   given up.
3. ``guided``: the saddle points are grouped into clusters (linked at a few distances,
   so boards of any size group); each cluster with about as many points as the board
   has corners (``n`` to ``max_cluster_factor * n``) is a candidate, and the classic
   detector (without ``CALIB_CB_FAST_CHECK``: the cluster already says a board is likely)
   runs on the full-resolution window around it,
   resampled like the ROI, best candidates first, while the budget lasts. Noise and
   dense texture form one huge cluster or only tiny ones, so they cost the saddle step
   alone; a board on clutter still forms its own cluster at the link distance of its
   corner spacing.
4. ``downscaled``: the classic detector with ``CALIB_CB_FAST_CHECK`` on the whole frame:
   on a clean frame (at most ``whole_max_peaks_factor * n`` saddle points) at the search
   width but at most ``whole_clean_max_px`` pixels, after the guided windows; on a cluttered
   one downscaled to ``whole_max_px`` pixels (cheap; it finds large boards), before them.

There is no unbounded full-resolution pass any more: small, far boards are found by the
``guided`` windows, which are cut from the full-resolution frame (and upsampled up to 2x).

The saddle threshold is lowered for dim, low-contrast frames (it scales with the square
of the frame's max - min range below 200 DN), because the saddle strength does.

No skipped frame (issue 21 item 1): the track's prediction orders the search and chooses and
sizes the first window, but it never skips a frame. When the board is predicted closer than
``overflow_margin_squares`` squares to the frame's edge (or past it), or when the predicted
window misses, the search goes on in the same frame: the saddle clusters, the guided windows
and the bounded whole frame, as for a frame without a track. (Until issue 21 such frames were
skipped, and a failed whole-frame search was skipped on the next 3 frames: on a 5 fps camera
whose views jump, a third of the boards in full view were never searched.) The cost bound comes
from the bounds of each search (``max_window_px``, ``max_windows``, ``whole_max_px``, the search
width) and their sum ``budget_px``, not from skipping.

The corners are then refined with ``cornerSubPix`` at the full resolution with a
half-window of half the board's shorter square side but at least 5 px (OpenCV's tutorial
window), at most that side less 2 px and at most ``subpix_max_half_win``: a window
shorter than a motion blur walks the corner along the blur, one that reaches the next
corner is pulled by it. (0.45 squares refined in the
upsampled ROI was 25 % worse on boards of 7-12 px squares than OpenCV's tutorial window
of 5 px: 0.095 vs 0.074 px RMS, and 4 px 0.086; 0.7 of the side was better still on a
straight approach but four times worse on the landing descent, 0.19 vs 0.05 % of range at
2.5-3 m.) A grid
whose corners are out of line (:func:`grid_is_regular`) is refused; when only the
refinement broke it, the unrefined corners are kept.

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
from enum import StrEnum

import cv2
import numpy as np

from rpa_camera.target import ChessboardTarget, grid_is_regular, square_size_px

_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


@dataclass(frozen=True)
class DetectorConfig:
    search_width_px: int = 640
    """Width of the downscaled whole-frame saddle search (0: the full resolution)."""
    target_square_px: float = 16.0
    """The ROI is resampled so one square spans about this many pixels."""
    roi_margin: float = 0.5
    """Margin added on each side of the predicted corner box, as a fraction of its size."""
    roi_min_margin_px: float = 32.0
    saddle_threshold: float = 400.0
    """Saddle strength (``Ixy^2 - Ixx Iyy`` of the blurred, downscaled 8-bit image) of a corner candidate."""
    budget_px: int = 300_000
    """Work budget of one frame: the classic detector is given at most this many pixels in all (ROI,
    guided windows, whole frame); a window that would pass it is not started, and the guided windows
    leave the clean whole frame its share. Work, not time: the same boards are found on any CPU (the
    defaults fit ROI + 3 windows + the whole frame: 40 000 + 3 x 40 000 + 100 000)."""
    cpu_time_scale: float = 1.0
    """Test seam: the factor on the CPU time the detector measures (``last_cpu_ms``), as a core this
    many times slower would see it. No search decision reads the clock, so it changes no detection."""
    max_window_px: int = 40_000
    """Largest guided/ROI window (after resampling) the classic detector is given, pixels."""
    whole_max_px: int = 80_000
    """Largest downscaled whole cluttered frame the classic detector is given, pixels: 80 000 finds
    every board of the 26 real OpenCV sample views (60 000 missed 4 tilted ones) and kept the
    worst adversarial frame at 55 ms here (90 000: 76 ms)."""
    whole_clean_max_px: int = 100_000
    """Largest downscaled whole clean frame, pixels (at most the search width): the search of a board cut
    by the frame's edge fails slowly, and since no frame is skipped it runs on every frame of the
    landing's last half metre: 96 ms p95 CPU at 640 x 360 (230 400 px), 41 ms at 100 000, with the same
    detections on the non-smooth sequences and the landing (issue 21)."""
    max_windows: int = 3
    """At most this many guided windows per frame."""
    max_cluster_factor: float = 3.0
    """A cluster of more than this many times the board's corners is clutter, not a board."""
    whole_max_peaks_factor: float = 6.0
    """The whole frame is searched at the search width only with at most this many times n saddle points."""
    subpix: bool = True
    subpix_max_half_win: int = 8
    overflow_margin_squares: float = 0.4
    """A predicted inner corner closer than this many squares to the frame's edge: the board is cut."""


class DetectorPath(StrEnum):
    """Which search found the board (see the module docstring); the value is VpsStatus.detector_path."""

    ROI = "roi"
    GUIDED = "guided"
    DOWNSCALED = "downscaled"


@dataclass
class Detection:
    corners: np.ndarray
    """(N, 2) float64 corner pixels in the full-resolution (distorted) image, target order."""
    path: DetectorPath
    square_px: float


_LINK_RADII_PX = (2, 4, 8, 16, 32)
"""Saddle points closer than twice one of these (search-scale pixels) are linked into a cluster."""


class ChessboardDetector:
    """Detector for one image stream (it keeps the last frame's timing and window count)."""

    def __init__(self, target: ChessboardTarget, config: DetectorConfig = DetectorConfig()) -> None:
        self.target = target
        self.config = config
        self.last_timing_ms: dict[str, float] = {}
        self.last_windows = 0
        self.last_over_budget = False
        self.last_pixels = 0
        """Pixels the classic detector was given in the last frame (what ``budget_px`` counts)."""
        self.last_cpu_ms = 0.0
        """CPU time of the last frame's search, times ``cpu_time_scale``."""
        self.last_overflow = False

    def detect(self, gray: np.ndarray, predicted: np.ndarray | None = None) -> Detection | None:
        """Find the board in the 8-bit ``gray`` image; ``predicted`` (N, 2): where the track expects it.

        The prediction only orders the search (its window first) and sizes that window; a frame is never
        skipped because of it: when the predicted window misses (or the prediction says the board is cut
        by the frame's edge), the bounded whole-frame search runs in the same frame."""
        cfg = self.config
        self.last_timing_ms = timing = {}
        self.last_windows = 0
        self.last_pixels = 0
        self.last_over_budget = False
        t_start = time.perf_counter()
        cpu_start = time.thread_time()
        h, w = gray.shape[:2]
        n = self.target.n_corners
        self.last_overflow = False
        try:
            return self._search(gray, predicted, t_start, timing, h, w, n)
        finally:
            self.last_cpu_ms = (time.thread_time() - cpu_start) * 1e3 * cfg.cpu_time_scale

    def _search(self, gray: np.ndarray, predicted: np.ndarray | None, t_start: float, timing: dict,
                h: int, w: int, n: int) -> Detection | None:
        cfg = self.config
        if predicted is not None:
            p = np.asarray(predicted, dtype=np.float64).reshape(-1, 2)
            sq = square_size_px(p, self.target)
            edge = cfg.overflow_margin_squares * sq
            if (p.min(axis=0) < edge).any() or (p.max(axis=0) > np.array([w - 1, h - 1]) - edge).any():
                self.last_overflow = True  # predicted cut by the frame edge: no ROI, the whole frame instead
                timing["overflow"] = (time.perf_counter() - t_start) * 1e3
            else:
                det = self._detect_window(gray, p.min(axis=0), p.max(axis=0), sq, DetectorPath.ROI)
                timing["roi"] = (time.perf_counter() - t_start) * 1e3 - timing.get("subpix", 0.0)
                if isinstance(det, Detection):
                    return det
        t0 = time.perf_counter()
        scale = cfg.search_width_px / w if cfg.search_width_px and cfg.search_width_px < w else 1.0
        small = cv2.resize(gray, (round(w * scale), max(1, round(h * scale))), interpolation=cv2.INTER_AREA) \
            if scale < 1.0 else gray
        lo_dn, hi_dn, _, _ = cv2.minMaxLoc(small)
        threshold = cfg.saddle_threshold * float(np.clip(((hi_dn - lo_dn) / 200.0) ** 2, 0.05, 1.0))  # dim frames
        peaks, strength = saddle_peaks(small, threshold)
        whole_scale = scale  # the whole-frame search stays at the search width
        if len(peaks) < n and scale < 1.0:  # a far board's corners merge at the search width: full size
            scale, small = 1.0, gray
            peaks, strength = saddle_peaks(gray, threshold)
        timing["saddle"] = (time.perf_counter() - t0) * 1e3
        if len(peaks) < n:
            return None
        clean = len(peaks) <= cfg.whole_max_peaks_factor * n  # few corners: the classic detector is cheap
        if not clean:  # large boards in clutter: the whole frame, small enough to be cheap, first
            det = self._whole_search(gray, whole_scale, clean)
            if det is not None:
                return det
        t0 = time.perf_counter()
        boxes = saddle_clusters(peaks, strength, small.shape, n, cfg.max_cluster_factor)
        timing["clusters"] = (time.perf_counter() - t0) * 1e3
        cells = (self.target.inner_cols + 1) * (self.target.inner_rows + 1)
        # the clean whole frame comes last: the windows leave it its share (when it fits at all)
        reserve = self._whole_pixels(h, w, whole_scale, clean) if clean else 0
        reserve = reserve if reserve <= cfg.budget_px else 0
        for lo, hi, spacing in boxes[:cfg.max_windows]:
            t0 = time.perf_counter()
            lo_f, hi_f = (lo + 0.5) / scale - 0.5, (hi + 0.5) / scale - 0.5
            # The corners' own spacing sizes the window's resampling: the box alone overestimates the
            # squares of a tilted board, and shrinking by it makes the foreshortened ones too small.
            sq = spacing / scale if spacing > 0 else math.sqrt(float(np.prod(hi_f - lo_f + 1.0)) / cells)
            sub0 = timing.get("subpix", 0.0)
            det = self._detect_window(gray, lo_f, hi_f, sq, DetectorPath.GUIDED, fast_check=False, reserve=reserve)
            if det is False:  # over the budget: no further window either
                break
            self.last_windows += 1
            timing["guided"] = timing.get("guided", 0.0) + (time.perf_counter() - t0) * 1e3 - \
                (timing.get("subpix", 0.0) - sub0)
            if det is not None:
                return det
        return self._whole_search(gray, whole_scale, clean) if clean else None

    def _afford(self, pixels: int) -> bool:
        """Charge ``pixels`` of classic-detector input to this frame's work budget; False (nothing
        charged) when they would pass ``budget_px``."""
        if self.last_pixels + pixels > self.config.budget_px:
            self.last_over_budget = True
            return False
        self.last_pixels += pixels
        return True

    # ---- internals ------------------------------------------------------------------------------
    def _whole_scale(self, h: int, w: int, scale: float, clean: bool) -> float:
        cap = self.config.whole_clean_max_px if clean else self.config.whole_max_px
        return min(scale, math.sqrt(cap / (w * h)))

    def _whole_pixels(self, h: int, w: int, scale: float, clean: bool) -> int:
        s = min(self._whole_scale(h, w, scale, clean), 1.0)
        return round(w * s) * max(1, round(h * s))

    def _whole_search(self, gray: np.ndarray, scale: float, clean: bool) -> Detection | None:
        """The classic detector on the whole frame: at the search width when clean, else at ``whole_max_px``."""
        h, w = gray.shape[:2]
        s = self._whole_scale(h, w, scale, clean)
        if not self._afford(self._whole_pixels(h, w, scale, clean)):
            return None
        whole = cv2.resize(gray, (round(w * s), max(1, round(h * s))), interpolation=cv2.INTER_AREA) \
            if s < 1.0 else gray
        t0 = time.perf_counter()
        ok, c = cv2.findChessboardCorners(whole, self.target.pattern_size, flags=_FLAGS | cv2.CALIB_CB_FAST_CHECK)
        self.last_timing_ms["downscaled"] = (time.perf_counter() - t0) * 1e3
        if not ok:
            return None
        return self._finish(gray, (c.reshape(-1, 2).astype(np.float64) + 0.5) / s - 0.5, DetectorPath.DOWNSCALED)

    def _detect_window(self, gray: np.ndarray, lo: np.ndarray, hi: np.ndarray, sq: float,
                       path: DetectorPath, fast_check: bool = False, reserve: int = 0) -> Detection | bool | None:
        """The classic detector on the box ``lo``..``hi`` of inner corners (squares of ``sq`` px), resampled;
        False when the window (with ``reserve`` pixels kept for a later search) would pass the budget."""
        cfg = self.config
        h, w = gray.shape[:2]
        # The outer squares lie one square beyond the inner corners, plus a margin: a wide one around a
        # predicted box (the board moved since), a small one around the saddle points actually seen
        # (a wide one would spend the window's pixel budget on background and shrink the squares).
        margin, min_margin = (cfg.roi_margin, cfg.roi_min_margin_px) if path == DetectorPath.ROI else (0.05, 4.0)
        m = np.maximum(min_margin, margin * (hi - lo)) + 1.5 * sq
        x0, y0 = np.floor(np.maximum(lo - m, 0)).astype(int)
        x1, y1 = np.ceil(np.minimum(hi + m, [w - 1, h - 1])).astype(int)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        crop = gray[y0:y1 + 1, x0:x1 + 1]
        a = float(np.clip(cfg.target_square_px / max(sq, 1e-3), 0.2, 2.0))
        a = min(a, math.sqrt(cfg.max_window_px / crop.size))  # bounded input, bounded cost
        size = round(crop.shape[1] * a) * round(crop.shape[0] * a) if abs(a - 1.0) > 0.1 else crop.size
        if self.last_pixels + size + reserve > cfg.budget_px or not self._afford(size):
            self.last_over_budget = True
            return False
        if abs(a - 1.0) > 0.1:
            # (bilinear when enlarging: the window only feeds the detector; the corners are refined at full size)
            crop_s = cv2.resize(crop, None, fx=a, fy=a, interpolation=cv2.INTER_AREA if a < 1 else cv2.INTER_LINEAR)
        else:
            crop_s, a = crop, 1.0
        flags = _FLAGS | cv2.CALIB_CB_FAST_CHECK if fast_check else _FLAGS
        ok, c = cv2.findChessboardCorners(crop_s, self.target.pattern_size, flags=flags)
        if not ok:
            return None
        c = (c.reshape(-1, 2).astype(np.float64) + 0.5) / a - 0.5 + [x0, y0]
        return self._finish(gray, c, path)

    def _finish(self, gray: np.ndarray, c: np.ndarray, path: DetectorPath) -> Detection | None:
        sq = square_size_px(c, self.target)
        if self.config.subpix:
            t0 = time.perf_counter()
            refined = _subpix(gray, c, self.target, self.config.subpix_max_half_win)
            regular = grid_is_regular(refined, self.target)
            if not regular and grid_is_regular(c, self.target):
                regular = True  # cornerSubPix broke a good grid (it can, on strong motion blur): keep it
            else:
                c = refined
            self.last_timing_ms["subpix"] = self.last_timing_ms.get("subpix", 0.0) + (time.perf_counter() - t0) * 1e3
            return Detection(c, path, sq) if regular else None
        return Detection(c, path, sq) if grid_is_regular(c, self.target) else None


_MAX_BOX_FILL = 4.0  # box area / (points x spacing^2) above which a cluster is texture, not a grid


def saddle_clusters(peaks: np.ndarray, strength: np.ndarray, shape: tuple[int, ...], n: int,
                    max_factor: float = 3.0) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Boxes (lo, hi, spacing) of clusters of strong saddle points that could be a board of ``n`` corners,
    best first; ``spacing`` is the cluster's median nearest-neighbour distance (about a square, and
    the short side of a square on a tilted board), 0 when unknown.

    A board's inner corners are among the strongest saddles of a frame, so only the
    ``max_factor * n`` strongest points take part (which also bounds the cost). They are
    linked when closer than twice a link radius, for each radius of ``_LINK_RADII_PX``
    (single linkage); a cluster of ``0.6 n`` to ``2 n`` points is a candidate. First comes
    the box of all of them when it is compact (a clean frame); then clusters ranked by how
    alike their nearest-neighbour distances are (a grid) and how close their count is to
    ``n``, duplicates (the same points at several radii) dropped. Random texture spreads
    its strongest points over the whole frame.
    """
    h, w = shape[:2]
    k = int(max_factor * n)
    if len(peaks) > k:
        peaks = peaks[np.argpartition(-strength, k)[:k]]
    found: list[tuple[float, np.ndarray, np.ndarray, float]] = []
    d = np.linalg.norm(peaks[:, None, :] - peaks[None, :, :], axis=2)
    if len(peaks) >= n:
        lo, hi = peaks.min(axis=0), peaks.max(axis=0)
        if np.prod(hi - lo + 1.0) < 0.25 * w * h:
            found.append((-1.0, lo, hi, 0.0))
    for r in _LINK_RADII_PX:
        for idx in _components(d <= 2 * r):
            if not 0.6 * n <= len(idx) <= 2 * n:
                continue
            pts = peaks[idx]
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            if any(np.abs(lo - l2).max() <= r and np.abs(hi - h2).max() <= r for _, l2, h2, _s in found):
                continue
            # a grid's nearest-neighbour distances are alike; random points' are not (Rayleigh)
            dd = d[np.ix_(idx, idx)] + np.diag(np.full(len(idx), np.inf))
            nn = dd.min(axis=1)
            spacing = max(float(np.median(nn)), 1e-9)
            # A grid fills its box: about one spacing squared per point (1.4-1.6 measured on real
            # tilted boards, up to ~3 rotated in perspective). Fine texture linked at a large radius
            # gives a box many times that (6-12 measured): not a board, so not worth a window.
            if float(np.prod(hi - lo + 1.0)) > _MAX_BOX_FILL * len(idx) * spacing * spacing:
                continue
            regular = float(np.mean(np.abs(nn / spacing - 1.0) < 0.35))
            found.append(((1.0 - regular) + 0.5 * abs(len(idx) / n - 1.0), lo, hi, spacing))
    found.sort(key=lambda f: f[0])
    return [(lo, hi, spacing) for _, lo, hi, spacing in found]


def _components(adj: np.ndarray) -> list[np.ndarray]:
    """Connected components of a small symmetric boolean adjacency matrix with a true diagonal (index
    arrays, ascending, ordered by their smallest index): every node takes the smallest label among its
    neighbours, with pointer jumping, until no label changes (vectorised; 3x faster than growing one
    component at a time on the saddle points of the landing frames, same output)."""
    n = len(adj)
    labels = np.arange(n)
    while True:
        new = np.minimum(labels, np.where(adj, labels[None, :], n).min(axis=1, initial=n))
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    order = np.argsort(labels, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(labels[order])) + 1) if n else []


def saddle_points(gray: np.ndarray, threshold: float) -> np.ndarray:
    """(K, 2) pixel positions of the local maxima of the saddle strength above ``threshold``."""
    return saddle_peaks(gray, threshold)[0]


def saddle_peaks(gray: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 2) and strengths (K,) of the local maxima of the saddle strength above ``threshold``.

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
    return np.column_stack([xs, ys]).astype(np.float64), s[ys, xs].astype(np.float64)


_NMS_KERNEL = np.ones((5, 5), np.uint8)


def subpix_half_window(corners: np.ndarray, target: ChessboardTarget, max_half: int) -> int:
    """``cornerSubPix``'s half-window for these corners: half the shorter square side (the median
    spacing along rows or along columns, whichever is smaller) but at least 5 px, at most that side
    less 2 px."""
    g = np.asarray(corners, dtype=np.float64).reshape(target.inner_rows, target.inner_cols, 2)
    side = min(float(np.median(np.linalg.norm(np.diff(g, axis=1), axis=2))),
               float(np.median(np.linalg.norm(np.diff(g, axis=0), axis=2))))
    return int(np.clip(min(max(round(0.5 * side), 5), math.floor(side - 2.0)), 2, max_half))


def _subpix(gray: np.ndarray, c: np.ndarray, target: ChessboardTarget, max_half: int) -> np.ndarray:
    half = subpix_half_window(c, target, max_half)
    pts = np.ascontiguousarray(c, dtype=np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(gray, pts, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return pts.reshape(-1, 2).astype(np.float64)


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
