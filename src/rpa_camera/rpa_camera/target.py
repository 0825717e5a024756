"""Calibration / positioning targets: the one home of the chessboard's and the ChArUco pad's geometry.

The TARGET frame (the frame ``cv2.solvePnP`` returns for :attr:`ChessboardTarget.object_points`)::

                 x (along the columns, c = 0 .. inner_cols-1)
        O------->------------------------------+
        |  \\ origin = first inner corner        |      seen from the FRONT (the printed side),
        |   #   .   #   .   #                  |      the side a camera looks at;
        v   .   #   .   #   .                  |      z = 0 on the board,
        y   #   .   #   .   #                  |      z points INTO the board
      (rows,                                   |      (away from the camera), so
       r = 0 ..   ...                          |      x, y, z is right-handed.
       inner_rows-1)                           |
        +--------------------------------------+
         <- white border border_m all around ->

    corner (c, r)  ->  (c * square_size_m, r * square_size_m, 0)
    index          =   r * inner_cols + c        (row-major, as findChessboardCorners
                                                   returns for pattern_size=(inner_cols, inner_rows))

The squares span ``x`` from ``-square_size_m`` to ``inner_cols * square_size_m`` (there are
``inner_cols + 1`` squares in a row) and likewise in ``y``. The square that touches the first
inner corner from outside (its cell is ``(-1, -1)``) is BLACK; a cell ``(i, j)`` (``x`` in
``[i, i+1) * square``) is black when ``i + j`` is even. The white border of ``border_m`` surrounds
the squares, so the outline of the printed board is :attr:`ChessboardTarget.extent_m`.

A camera with identity orientation in this frame (optical z = target z, x = x, y = y) looks
straight at the front of the board, with image columns along the board's columns.

:class:`CharucoTarget` (a ChArUco board: a chessboard with an ArUco marker in each white square,
OpenCV's ``cv2.aruco.CharucoBoard``, not the legacy pattern) uses the same frame and colours: its
``squares_x`` x ``squares_y`` squares have ``squares_x - 1`` x ``squares_y - 1`` inner corners, the
origin is the first inner corner (OpenCV's board origin, the outer corner of the top-left black
square, is at ``(-square, -square)``), and ChArUco corner id ``k`` is inner corner
``(k % (squares_x - 1), k // (squares_x - 1))``. The markers are ``dictionary`` ids ``first_id ..``
in OpenCV's order (white squares, row by row). A *nested* pad (``inner``) prints a smaller ChArUco
board, with the next marker ids, over the centre of the large one, for the last decimetres of a
landing; the large board's corners whose squares it covers are dropped. Every board's corners are
in the one target frame (:attr:`CharucoTarget.object_points`, indexed by :attr:`CharucoTarget.levels`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rpa_camera.errors import TargetError


class _GridOutline:
    """The outline of a board of ``inner_cols`` x ``inner_rows`` inner corners of ``square_size_m``
    with a white ``border_m`` (the chessboard's and the ChArUco board's; the frame of the module doc)."""

    inner_cols: int
    inner_rows: int
    square_size_m: float
    border_m: float | None

    @property
    def squares_extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the black/white squares (without the border)."""
        sq = self.square_size_m
        return (-sq, self.inner_cols * sq, -sq, self.inner_rows * sq)

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the whole printed board, white border included."""
        x0, x1, y0, y1 = self.squares_extent_m
        b = float(self.border_m)
        return (x0 - b, x1 + b, y0 - b, y1 + b)

    @property
    def size_m(self) -> tuple[float, float]:
        """``(width, height)`` of the whole printed board, white border included."""
        x0, x1, y0, y1 = self.extent_m
        return (x1 - x0, y1 - y0)

    @property
    def outline_points(self) -> np.ndarray:
        """(4, 3) corners of the printed board (border included), clockwise seen from the front."""
        x0, x1, y0, y1 = self.extent_m
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    @property
    def center(self) -> np.ndarray:
        """(3,) centre of the inner-corner grid (= centre of the printed board)."""
        return np.array([(self.inner_cols - 1) * self.square_size_m / 2.0,
                         (self.inner_rows - 1) * self.square_size_m / 2.0, 0.0])


@dataclass(frozen=True)
class ChessboardTarget(_GridOutline):
    """A planar chessboard of ``inner_cols`` x ``inner_rows`` inner corners.

    ``border_m`` is the white margin around the outer squares (``None``: one square).
    """

    inner_cols: int
    inner_rows: int
    square_size_m: float
    border_m: float | None = None

    def __post_init__(self) -> None:
        _set_counts(self, ("inner_cols", "inner_rows"), 2, "chessboard")
        sq = _positive_float("square_size_m", self.square_size_m)
        object.__setattr__(self, "square_size_m", sq)
        object.__setattr__(self, "border_m", _border(self.border_m, sq, "chessboard"))

    @property
    def description(self) -> str:
        return (f"chessboard {self.inner_cols}x{self.inner_rows} inner corners, "
                f"{self.square_size_m * 1000:.1f} mm squares")

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def pattern_size(self) -> tuple[int, int]:
        """``(inner_cols, inner_rows)``, the ``patternSize`` of ``cv2.findChessboardCorners``."""
        return (self.inner_cols, self.inner_rows)

    @property
    def n_corners(self) -> int:
        return self.inner_cols * self.inner_rows

    @property
    def object_points(self) -> np.ndarray:
        """(N, 3) float64 inner corners in the target frame, in OpenCV's row-major order."""
        c, r = np.meshgrid(np.arange(self.inner_cols), np.arange(self.inner_rows))
        pts = np.zeros((self.n_corners, 3))
        pts[:, 0] = c.reshape(-1) * self.square_size_m
        pts[:, 1] = r.reshape(-1) * self.square_size_m
        return pts

    # ---- appearance ---------------------------------------------------------------------------
    def reflectance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance at target-frame points: 0.0 black, 1.0 white, NaN off the board."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        sq = self.square_size_m
        i = np.floor(x / sq)
        j = np.floor(y / sq)
        sx0, sx1, sy0, sy1 = self.squares_extent_m
        in_squares = (x >= sx0) & (x < sx1) & (y >= sy0) & (y < sy1)
        out = np.where(in_squares & ((i + j) % 2 == 0), 0.0, 1.0)
        ex0, ex1, ey0, ey1 = self.extent_m
        on_board = (x >= ex0) & (x < ex1) & (y >= ey0) & (y < ey1)
        return np.where(on_board, out, np.nan)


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


def _set_counts(obj: object, names: tuple[str, ...], minimum: int, what: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
            raise TargetError(f"{what} {name} must be an integer >= {minimum}, got {v!r}")
        object.__setattr__(obj, name, int(v))


def _border(v: object, square: float, what: str) -> float:
    """A white border in metres, >= 0 (None: one square)."""
    try:
        border = square if v is None else float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TargetError(f"{what} border_m must be a number, got {v!r}") from None
    if not math.isfinite(border) or border < 0:
        raise TargetError(f"{what} border_m must be >= 0, got {border}")
    return border


def _positive_float(name: str, v: object, what: str = "chessboard") -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TargetError(f"{what} {name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise TargetError(f"{what} {name} must be > 0, got {v!r}")
    return f


TARGET_TYPES = ("chessboard", "charuco")
"""The values of the ``target_type`` parameters."""

ARUCO_DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000", "DICT_5X5_50",
                      "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000", "DICT_6X6_50", "DICT_6X6_100",
                      "DICT_6X6_250", "DICT_6X6_1000", "DICT_ARUCO_ORIGINAL")


@dataclass(frozen=True)
class CharucoLevel:
    """One printed ChArUco board of a pad: ``board`` (its own geometry, in its own target frame),
    ``origin_m`` (its first inner corner in the pad's frame) and ``index`` (for each of its ChArUco
    corner ids, the row of :attr:`CharucoTarget.object_points`, -1 where the corner is not used)."""

    board: CharucoTarget
    origin_m: np.ndarray
    index: np.ndarray


@dataclass(frozen=True)
class CharucoTarget(_GridOutline):
    """A ChArUco board of ``squares_x`` x ``squares_y`` squares of ``square_size_m`` with markers of
    ``marker_size_m`` from ``dictionary`` (ids from ``first_id``), a white ``border_m`` (None: one
    square) and optionally an ``inner`` ChArUco board printed over its centre (a nested pad; same
    dictionary, ids after this board's). See the module docstring for the frame."""

    squares_x: int
    squares_y: int
    square_size_m: float
    marker_size_m: float
    dictionary: str = "DICT_4X4_100"
    first_id: int = 0
    border_m: float | None = None
    inner: CharucoTarget | None = None

    def __post_init__(self) -> None:
        _set_counts(self, ("squares_x", "squares_y"), 3, "charuco")
        sq = _positive_float("square_size_m", self.square_size_m, "charuco")
        mk = _positive_float("marker_size_m", self.marker_size_m, "charuco")
        if mk >= sq:
            raise TargetError(f"charuco marker_size_m ({mk}) must be smaller than square_size_m ({sq})")
        object.__setattr__(self, "square_size_m", sq)
        object.__setattr__(self, "marker_size_m", mk)
        if self.dictionary not in ARUCO_DICTIONARIES:
            raise TargetError(f"unknown ArUco dictionary '{self.dictionary}' (known: {', '.join(ARUCO_DICTIONARIES)})")
        if isinstance(self.first_id, bool) or not isinstance(self.first_id, (int, np.integer)) or self.first_id < 0:
            raise TargetError(f"charuco first_id must be an integer >= 0, got {self.first_id!r}")
        object.__setattr__(self, "first_id", int(self.first_id))
        if self.first_id + self.n_markers > self.dictionary_size:
            raise TargetError(f"charuco board needs marker ids {self.first_id}..{self.first_id + self.n_markers - 1} "
                              f"but {self.dictionary} has {self.dictionary_size}")
        object.__setattr__(self, "border_m", _border(self.border_m, sq, "charuco"))
        if self.inner is not None:
            self._check_inner(self.inner)

    def _check_inner(self, inner: CharucoTarget) -> None:
        if not isinstance(inner, CharucoTarget):
            raise TargetError(f"a nested pad's inner board must be a CharucoTarget, got {type(inner).__name__}")
        if inner.dictionary != self.dictionary:
            raise TargetError(f"a nested pad's boards share one dictionary: {inner.dictionary} != {self.dictionary}")
        if inner.first_id < self.first_id + self.n_markers:
            raise TargetError(f"the inner board's marker ids must follow the outer board's: first_id >= "
                              f"{self.first_id + self.n_markers}, got {inner.first_id}")
        ix0, ix1, iy0, iy1 = np.array(inner.extent_m) + np.repeat(self._inner_origin(inner)[:2], 2)
        sx0, sx1, sy0, sy1 = self.squares_extent_m
        if ix0 < sx0 or ix1 > sx1 or iy0 < sy0 or iy1 > sy1:
            raise TargetError("the inner board (border included) must fit inside the outer board's squares")

    def _inner_origin(self, inner: CharucoTarget) -> np.ndarray:
        return self.center - inner.center

    @property
    def description(self) -> str:
        d = (f"ChArUco {self.squares_x}x{self.squares_y} squares of {self.square_size_m * 1000:.1f} mm, "
             f"{self.marker_size_m * 1000:.1f} mm {self.dictionary} markers from id {self.first_id}")
        return d if self.inner is None else f"{d}, with a {self.inner.description} over its centre"

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def inner_cols(self) -> int:
        return self.squares_x - 1

    @property
    def inner_rows(self) -> int:
        return self.squares_y - 1

    @property
    def n_markers(self) -> int:
        """Markers on this board (one per white square; not counting an inner board's)."""
        return self.squares_x * self.squares_y // 2

    @property
    def marker_ids(self) -> np.ndarray:
        return np.arange(self.first_id, self.first_id + self.n_markers)

    @property
    def dictionary_size(self) -> int:
        return int(self.aruco_dictionary().bytesList.shape[0])

    def aruco_dictionary(self):  # -> cv2.aruco.Dictionary
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self):  # -> cv2.aruco.CharucoBoard
        """This board alone (not its inner one) as OpenCV's ``CharucoBoard`` (origin at ``(-sq, -sq)``
        of this frame)."""
        import cv2

        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_size_m, self.marker_size_m,
                                      self.aruco_dictionary(), self.marker_ids.astype(np.int32))

    @property
    def corner_points(self) -> np.ndarray:
        """(inner_cols * inner_rows, 3) this board's ChArUco corners by id, in its own frame."""
        c, r = np.meshgrid(np.arange(self.inner_cols), np.arange(self.inner_rows))
        pts = np.zeros((self.inner_cols * self.inner_rows, 3))
        pts[:, 0] = c.reshape(-1) * self.square_size_m
        pts[:, 1] = r.reshape(-1) * self.square_size_m
        return pts

    @property
    def levels(self) -> tuple[CharucoLevel, ...]:
        """The printed boards, outer first; each maps its ChArUco ids to rows of :attr:`object_points`."""
        return self._layout()[0]

    @property
    def object_points(self) -> np.ndarray:
        """(N, 3) every used ChArUco corner of the pad (all boards) in the target frame."""
        return self._layout()[1]

    @property
    def n_corners(self) -> int:
        return len(self.object_points)

    def _layout(self) -> tuple[tuple[CharucoLevel, ...], np.ndarray]:
        cached = self.__dict__.get("_layout_cache")
        if cached is not None:
            return cached
        pts = self.corner_points
        keep = np.ones(len(pts), bool)
        inner_levels: tuple[CharucoLevel, ...] = ()
        if self.inner is not None:
            origin = self._inner_origin(self.inner)
            ix0, ix1, iy0, iy1 = np.array(self.inner.extent_m) + np.repeat(origin[:2], 2)
            sq = self.square_size_m
            # drop a corner whose four squares touch the inner board (its neighbourhood is overprinted)
            keep = ~((pts[:, 0] + sq > ix0) & (pts[:, 0] - sq < ix1) & (pts[:, 1] + sq > iy0) & (pts[:, 1] - sq < iy1))
            inner_levels = self.inner.levels
        index = np.full(len(pts), -1)
        index[keep] = np.arange(int(keep.sum()))
        levels = [CharucoLevel(self, np.zeros(3), index)]
        all_pts = [pts[keep]]
        n = int(keep.sum())
        for lv in inner_levels:
            origin = self._inner_origin(self.inner) + lv.origin_m
            levels.append(CharucoLevel(lv.board, origin, np.where(lv.index >= 0, lv.index + n, -1)))
        if inner_levels:
            inner_pts = self.inner.object_points + self._inner_origin(self.inner)
            all_pts.append(inner_pts)
        out = (tuple(levels), np.vstack(all_pts))
        object.__setattr__(self, "_layout_cache", out)
        return out

    # ---- appearance ---------------------------------------------------------------------------
    def reflectance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Reflectance at target-frame points: 0.0 black, 1.0 white, NaN off the board."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        sq = self.square_size_m
        i = np.floor(x / sq).astype(np.int64) + 1  # OpenCV's square column / row
        j = np.floor(y / sq).astype(np.int64) + 1
        in_squares = (i >= 0) & (i < self.squares_x) & (j >= 0) & (j < self.squares_y)
        white = (i + j) % 2 == 1
        out = np.where(in_squares & ~white, 0.0, 1.0)
        # the marker in a white square: OpenCV numbers white squares row by row
        bits = self._marker_bits()  # (n_markers, ms + 2, ms + 2), 1 = white, border included
        cells = bits.shape[1]
        marker = (j * self.squares_x + i) // 2
        off = (sq - self.marker_size_m) / 2.0
        u = (x - (i - 1) * sq - off) / self.marker_size_m * cells
        v = (y - (j - 1) * sq - off) / self.marker_size_m * cells
        in_marker = in_squares & white & (u >= 0) & (u < cells) & (v >= 0) & (v < cells)
        m_idx = np.clip(marker, 0, self.n_markers - 1)
        bit = bits[m_idx, np.clip(v, 0, cells - 1).astype(np.int64), np.clip(u, 0, cells - 1).astype(np.int64)]
        out = np.where(in_marker, bit.astype(np.float64), out)
        ex0, ex1, ey0, ey1 = self.extent_m
        on_board = (x >= ex0) & (x < ex1) & (y >= ey0) & (y < ey1)
        out = np.where(on_board, out, np.nan)
        if self.inner is not None:
            o = self._inner_origin(self.inner)
            r = self.inner.reflectance(x - o[0], y - o[1])
            out = np.where(np.isnan(r), out, r)
        return out

    def _marker_bits(self) -> np.ndarray:
        cached = self.__dict__.get("_bits_cache")
        if cached is not None:
            return cached
        import cv2

        d = self.aruco_dictionary()
        ms = d.markerSize
        bits = np.zeros((self.n_markers, ms + 2, ms + 2), np.uint8)
        for k, mid in enumerate(self.marker_ids):
            bits[k, 1:-1, 1:-1] = cv2.aruco.Dictionary.getBitsFromByteList(d.bytesList[mid:mid + 1], ms)
        object.__setattr__(self, "_bits_cache", bits)
        return bits


Target = ChessboardTarget | CharucoTarget
"""Any target the renderer draws and the VPS positions on."""


def charuco_pad(squares_x: int, squares_y: int, square_size_m: float, marker_size_m: float,
                dictionary: str = "DICT_4X4_100", border_m: float | None = None, inner_squares: int = 0,
                inner_square_size_m: float = 0.0, inner_marker_size_m: float = 0.0) -> CharucoTarget:
    """A ChArUco pad from flat parameters (the nodes' ``charuco_*``): one board, or with
    ``inner_squares`` > 0 a nested pad whose inner ``inner_squares`` x ``inner_squares`` board
    (ids after the outer board's, a white border of one inner square) lies over the centre."""
    inner = None
    if inner_squares:
        inner = CharucoTarget(inner_squares, inner_squares, inner_square_size_m, inner_marker_size_m, dictionary,
                              squares_x * squares_y // 2, border_m=inner_square_size_m)
    return CharucoTarget(squares_x, squares_y, square_size_m, marker_size_m, dictionary, 0, border_m, inner)


PAD_DEFAULTS = {"squares_x": 8, "squares_y": 8, "square_size_m": 0.12, "marker_size_m": 0.09,
                "dictionary": "DICT_4X4_100", "border_m": 0.03, "inner_squares": 6, "inner_square_size_m": 0.03,
                "inner_marker_size_m": 0.0225}
"""The landing pad (:func:`nested_pad`): 1.02 m, 8 x 8 squares of 12 cm (markers 9 cm, DICT_4X4 ids
0-31) with 6 x 6 squares of 3 cm (markers 2.25 cm, ids 32-49) over its centre. Every edge lies on a
multiple of 3.75 mm, so the renderer's texture pyramid draws them without quantisation."""


def nested_pad(**overrides: object) -> CharucoTarget:
    """The landing pad of :data:`PAD_DEFAULTS` (any of its keys overridden)."""
    unknown = set(overrides) - set(PAD_DEFAULTS)
    if unknown:
        raise TargetError(f"unknown pad parameter(s): {', '.join(sorted(unknown))}")
    return charuco_pad(**{**PAD_DEFAULTS, **overrides})  # type: ignore[arg-type]


def charuco_from_params(p: Mapping[str, object]) -> CharucoTarget:
    """The ChArUco pad of the ``charuco_*`` values (missing ones: the defaults); TargetError when bad."""
    return charuco_pad(**{k: p.get(f"charuco_{k}", v) for k, v in PAD_DEFAULTS.items()})  # type: ignore[arg-type]


def target_from_params(p: Mapping[str, object]) -> Target:
    """The pad ``target_type`` selects: the ChArUco pad, or the chessboard of ``board_inner_cols``,
    ``board_inner_rows``, ``board_square_size_m`` (and ``board_border_m`` when given, < 0: one square)."""
    if p.get("target_type", "chessboard") == "charuco":
        return charuco_from_params(p)
    border = float(p.get("board_border_m", -1.0))  # type: ignore[arg-type]
    return ChessboardTarget(p["board_inner_cols"], p["board_inner_rows"], p["board_square_size_m"],  # type: ignore[arg-type]
                            None if border < 0 else border)
