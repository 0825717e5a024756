"""Calibration / positioning targets: the one home of the chessboard's geometry.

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rpa_camera.errors import TargetError


@dataclass(frozen=True)
class ChessboardTarget:
    """A planar chessboard of ``inner_cols`` x ``inner_rows`` inner corners.

    ``border_m`` is the white margin around the outer squares (``None``: one square).
    """

    inner_cols: int
    inner_rows: int
    square_size_m: float
    border_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("inner_cols", "inner_rows"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise TargetError(f"chessboard {name} must be an integer >= 2, got {v!r}")
            object.__setattr__(self, name, int(v))
        sq = _positive_float("square_size_m", self.square_size_m)
        object.__setattr__(self, "square_size_m", sq)
        border = sq if self.border_m is None else self.border_m
        try:
            border = float(border)
        except (TypeError, ValueError):
            raise TargetError(f"chessboard border_m must be a number, got {self.border_m!r}") from None
        if not math.isfinite(border) or border < 0:
            raise TargetError(f"chessboard border_m must be >= 0, got {border}")
        object.__setattr__(self, "border_m", border)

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


def _positive_float(name: str, v: object) -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TargetError(f"chessboard {name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise TargetError(f"chessboard {name} must be > 0, got {v!r}")
    return f
