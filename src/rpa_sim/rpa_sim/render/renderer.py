"""Inverse-mapping renderer of a planar target (a chessboard or a ChArUco pad, drawn from its
``reflectance``) seen through a calibrated (distorted) camera.

Once per camera (:class:`Renderer` construction): ``supersampling**2`` samples per pixel, on a
rotated grid (every sample of a pixel has its own x and its own y offset, so an edge's
position is resolved to 1/s**2 px whatever its direction), are undistorted with the camera
model's converged iterative undistortion into rays ``(x, y, 1)`` in normalised image
coordinates. Samples whose ray does not re-project onto themselves (where the lens model is
not invertible, e.g. the corners of a strong barrel ``k1`` alone) are invalid and black.

Per frame (:meth:`Renderer.render`): the board plane ``z = 0`` of the target frame maps to the
normalised image plane by the homography ``H = [r1 r2 t]`` of ``T_target_in_cam``; its
inverse, composed with the texture's scale, takes each precomputed ray to a texture
coordinate (one ``cv2.perspectiveTransform``: the ray-plane intersection) and one
``cv2.remap`` samples the board texture there; a box filter (``cv2.resize(INTER_AREA)``)
averages each pixel's samples. Lens distortion is therefore exact, not approximated by a
homography. Only the rows and columns that can see the board are computed.

The texture is a pyramid of grids anchored on the board so that every square edge lies on a
texel boundary; each frame picks the level whose texel is just under one sample spacing where
the board is most magnified, and samples it bilinearly. The bilinear ramp centred on each
edge is the sample's prefilter: it makes the rendered edge position continuous rather than
quantised (with exact point sampling, a fronto-parallel edge would lock to the 1/s**2 px grid),
and it never shifts an edge or a corner.

Outputs are grey ``uint8`` images in digital numbers (DN).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass

import cv2
import numpy as np
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import CharucoTarget, ChessboardTarget, Target
from rpa_sim.errors import SimError

BACKGROUNDS = ("grey", "gradient", "noise")
MAX_SUPERSAMPLING = 8
_RAY_TOLERANCE_PX = 1e-3  # a sample whose ray re-projects further than this is invalid
_MIN_DEPTH_M = 1e-6
MAX_TEXTURE_PX = 4096  # longest side of the finest texture level
DEFAULT_TEXEL_SAMPLES = 2.0  # default texel_px = this / supersampling


def sample_offsets(s: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, s) x and y offsets (px, from the pixel centre) of the samples of a pixel, indexed
    ``[j, i]`` (row, column of the sample in the pixel's block): the s x s grid rotated by
    atan(1/s), so all s**2 samples have distinct x and distinct y offsets."""
    j, i = np.mgrid[0:s, 0:s]
    off_x = (i * s + j + 0.5) / (s * s) - 0.5
    off_y = (j * s - i + (s - 1) + 0.5) / (s * s) - 0.5
    return off_x, off_y


@dataclass(frozen=True)
class Background:
    """What the camera sees around the board (static, in image space).

    ``kind``: ``"grey"`` (``level_dn`` everywhere), ``"gradient"`` (``level_dn`` +- ``amplitude_dn``
    from the top-left to the bottom-right corner) or ``"noise"`` (smooth random clutter of
    ``level_dn`` +- about ``amplitude_dn``, features of ``scale_px``, from ``seed``).
    """

    kind: str = "grey"
    level_dn: float = 110.0
    amplitude_dn: float = 50.0
    scale_px: float = 24.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in BACKGROUNDS:
            raise SimError(f"unknown background '{self.kind}' (known: {', '.join(BACKGROUNDS)})")
        for name in ("level_dn", "amplitude_dn", "scale_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SimError(f"background {name} must be a finite number >= 0, got {v!r}")
        if not 0 <= self.level_dn <= 255:
            raise SimError(f"background level_dn must be in [0, 255], got {self.level_dn}")
        if self.scale_px < 1:
            raise SimError(f"background scale_px must be >= 1, got {self.scale_px}")

    def image(self, width: int, height: int) -> np.ndarray:
        """The background as a (height, width) uint8 image."""
        if self.kind == "grey":
            img = np.full((height, width), self.level_dn, np.float32)
        elif self.kind == "gradient":
            u = np.linspace(-0.5, 0.5, width, dtype=np.float32)
            v = np.linspace(-0.5, 0.5, height, dtype=np.float32)
            img = self.level_dn + self.amplitude_dn * (u[None, :] + v[:, None])
        else:
            rng = np.random.default_rng(self.seed)
            gw = max(2, math.ceil(width / self.scale_px) + 1)
            gh = max(2, math.ceil(height / self.scale_px) + 1)
            coarse = rng.standard_normal((gh, gw)).astype(np.float32)
            img = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
            img = self.level_dn + self.amplitude_dn * img / max(float(img.std()), 1e-6) / 2.0
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def reproject(camera: CameraModel, xy: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of normalised image points (N, 2): ``camera.project`` of ``(x, y, 1)``.

    For ``plumb_bob`` and 8-coefficient ``rational_polynomial`` this evaluates OpenCV's
    distortion formula directly in numpy (``cv2.projectPoints`` always computes its Jacobian,
    about 10x the cost for millions of points); other models go through ``camera.project``.
    """
    d = camera.dist_coeffs
    if camera.distortion_model not in ("plumb_bob", "rational_polynomial") or d.size not in (4, 5, 8):
        return camera.project(np.column_stack([xy, np.ones(len(xy))]))
    k = np.zeros(8)
    k[: d.size] = d
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    K = camera.K  # cv2.projectPoints ignores a skew K[0, 1]; so does this
    return np.column_stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]])


def _in_chunks(fn, a: np.ndarray) -> np.ndarray:
    """``fn`` over row chunks of ``a`` on one thread per available core (OpenCV frees the GIL)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if n <= 1 or len(a) < 100_000:
        return fn(a)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n) as pool:
        return np.concatenate(list(pool.map(fn, np.array_split(a, n))))


class Renderer:
    """Renders ``target`` as seen by ``camera`` at any pose (grey uint8, DN).

    ``supersampling`` s: s x s samples per pixel, averaged (anti-aliasing; the cost grows with
    s**2). ``texel_px``: the texture level of each frame is the coarsest whose texel spans at most
    this many output pixels where the board is most magnified (the bilinear texture filter's
    width; smaller is sharper; default ``2 / s``). ``black_dn`` / ``white_dn`` are the DN of the
    black squares and of the white squares and border before any effect. Construction
    precomputes the ray of every sample (about 0.5-0.7 s per million samples here, 1280x720 at
    ss=2 is 3.7 M); reuse a Renderer rather than rebuilding it.
    """

    def __init__(self, camera: CameraModel, target: Target, supersampling: int = 2,
                 background: Background | None = None, black_dn: float = 25.0, white_dn: float = 225.0,
                 texel_px: float | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise SimError(f"camera must be a CameraModel, got {type(camera).__name__}")
        if not isinstance(target, (ChessboardTarget, CharucoTarget)):
            raise SimError(f"target must be a ChessboardTarget or a CharucoTarget, got {type(target).__name__}")
        if (isinstance(supersampling, bool) or not isinstance(supersampling, (int, np.integer))
                or not 1 <= supersampling <= MAX_SUPERSAMPLING):
            raise SimError(f"supersampling must be an integer in 1..{MAX_SUPERSAMPLING}, got {supersampling!r}")
        for name, v in (("black_dn", black_dn), ("white_dn", white_dn)):
            if not isinstance(v, (int, float)) or not 0 <= v <= 255:
                raise SimError(f"{name} must be in [0, 255], got {v!r}")
        self.camera = camera
        self.target = target
        self.supersampling = int(supersampling)
        self.background = background if background is not None else Background()
        if not isinstance(self.background, Background):
            raise SimError(f"background must be a Background, got {type(self.background).__name__}")
        self.black_dn = float(black_dn)
        self.white_dn = float(white_dn)
        self.texel_px = DEFAULT_TEXEL_SAMPLES / self.supersampling if texel_px is None else texel_px
        if not isinstance(self.texel_px, (int, float)) or not 0.05 <= self.texel_px <= 16:
            raise SimError(f"texel_px must be in [0.05, 16] px, got {texel_px!r}")
        self._build_rays()
        self._build_texture()
        s = self.supersampling
        self.background_image = self.background.image(camera.width, camera.height)
        bg = np.repeat(np.repeat(self.background_image, s, axis=0), s, axis=1) if s > 1 else self.background_image
        if self._invalid_idx.size:
            bg = bg.copy()
            bg.reshape(-1)[self._invalid_idx] = 0
        self._bg_ss = np.ascontiguousarray(bg)

    # ---- precomputation ---------------------------------------------------------------------
    def _build_rays(self) -> None:
        cam, s = self.camera, self.supersampling
        off_x, off_y = sample_offsets(s)
        # sample (i, j) of pixel (u, v) sits at row v*s + j, column u*s + i of the sample image
        u = (np.arange(cam.width)[None, :, None, None] + off_x[None, None, :, :]).transpose(0, 2, 1, 3)
        v = (np.arange(cam.height)[:, None, None, None] + off_y[None, None, :, :]).transpose(0, 2, 1, 3)
        hs, ws = cam.height * s, cam.width * s
        u = np.broadcast_to(u, (cam.height, s, cam.width, s)).reshape(-1)
        v = np.broadcast_to(v, (cam.height, s, cam.width, s)).reshape(-1)
        px = np.stack([u, v], axis=1)
        rays = _in_chunks(cam.undistort_points, px)
        err = np.linalg.norm(_in_chunks(lambda r: reproject(cam, r), rays) - px, axis=1)
        bad = ~(np.isfinite(err) & (err < _RAY_TOLERANCE_PX))
        rays[bad] = 0.0  # rendered black via _invalid_idx; 0 keeps perspectiveTransform finite
        self._invalid_idx = np.flatnonzero(bad)
        self.valid_fraction = 1.0 - self._invalid_idx.size / len(rays)
        self._rays = np.ascontiguousarray(rays.astype(np.float32).reshape(hs, ws, 2))
        rx = np.where(bad, np.nan, rays[:, 0]).reshape(hs, ws)
        ry = np.where(bad, np.nan, rays[:, 1]).reshape(hs, ws)
        with warnings.catch_warnings():  # a row or column without any valid ray is all-NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            self._col_x = (np.nanmin(rx, axis=0), np.nanmax(rx, axis=0))
            self._row_y = (np.nanmin(ry, axis=1), np.nanmax(ry, axis=1))

    def _build_texture(self) -> None:
        tg = self.target
        w, h = tg.size_m
        self._max_level = max(0, math.floor(math.log2(MAX_TEXTURE_PX * tg.square_size_m / max(w, h))))
        self._textures: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._probes = np.vstack([tg.object_points, tg.outline_points, tg.center])

    def texture(self, level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pyramid level ``level`` (2**level texels per square): ``(texture uint8, board (X, Y, 1)
        -> texture (col, row, 1) 3x3, (4, 2) board outline of the texture)``."""
        if level in self._textures:
            return self._textures[level]
        tg = self.target
        texel = tg.square_size_m / 2**level
        x0, x1, y0, y1 = tg.extent_m
        # texel m covers [m, m+1) * texel; keep those whose centre lies on the board
        m0, m1 = math.ceil(x0 / texel - 0.5), math.ceil(x1 / texel - 0.5)
        n0, n1 = math.ceil(y0 / texel - 0.5), math.ceil(y1 / texel - 0.5)
        cx = (np.arange(m0, m1) + 0.5) * texel
        cy = (np.arange(n0, n1) + 0.5) * texel
        refl = tg.reflectance(cx[None, :], cy[:, None])
        refl = np.nan_to_num(refl, nan=1.0)  # only rounding at the very edge can reach here
        tex = np.rint(self.black_dn + (self.white_dn - self.black_dn) * refl).astype(np.uint8)
        board_to_tex = np.array([[1 / texel, 0, -0.5 - m0], [0, 1 / texel, -0.5 - n0], [0, 0, 1.0]])
        outline = np.array([[m0, n0], [m1, n0], [m1, n1], [m0, n1]], float) * texel
        self._textures[level] = (tex, board_to_tex, outline)
        return self._textures[level]

    def level_for(self, T_target_in_cam: Pose) -> int:
        """The coarsest pyramid level whose texel spans at most ``texel_px`` pixels where the board
        (its corners, outline and centre) is most magnified in the image."""
        R, t = T_target_in_cam.R, T_target_in_cam.t
        p = self._probes @ R.T + t
        front = p[:, 2] > _MIN_DEPTH_M
        if not np.any(front):
            return 0
        G = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t]))  # normalised image -> board
        m = np.column_stack([p[front, :2] / p[front, 2:3], np.ones(int(front.sum()))])
        b = m @ G.T
        B = b[:, :2] / b[:, 2:3]
        J = (G[None, :2, :2] - B[:, :, None] * G[None, 2:3, :2]) / b[:, 2][:, None, None]  # d board / d normalised
        m_per_px = np.linalg.svd(J, compute_uv=False)[:, 1].min() / max(self.camera.fx, self.camera.fy)
        if not m_per_px > 0:
            return self._max_level
        need = self.target.square_size_m / (m_per_px * self.texel_px)  # texels per square
        return int(min(self._max_level, max(0, math.ceil(math.log2(max(need, 1.0))))))

    # ---- rendering --------------------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)

    def render(self, T_target_in_cam: Pose) -> np.ndarray:
        """(height, width) uint8 grey image of the board at this pose (target in camera frame).

        The board is seen from either side (from behind, ``T_target_in_cam.R[:, 2] @ t < 0``,
        its pattern shows mirrored); parts behind the camera are not drawn."""
        return self._downsample(self.render_supersampled(T_target_in_cam))

    def render_mean(self, poses: list[Pose]) -> np.ndarray:
        """(height, width) float32 mean of the renders at several poses (exact motion blur)."""
        acc = np.zeros((self.camera.height, self.camera.width), np.float32)
        for p in poses:
            acc += self.render(p)
        return acc / max(len(poses), 1)

    def render_supersampled(self, T_target_in_cam: Pose) -> np.ndarray:
        """The (s*height, s*width) uint8 image of samples, before the box filter."""
        if not isinstance(T_target_in_cam, Pose):
            raise SimError(f"a pose must be a Pose, got {type(T_target_in_cam).__name__}")
        R, t = T_target_in_cam.R, T_target_in_cam.t
        H = np.column_stack([R[:, 0], R[:, 1], t])  # board (X, Y, 1) -> camera ray
        if abs(np.linalg.det(H)) < 1e-12:
            return self._bg_ss.copy()  # the camera centre lies in the board plane: seen edge-on
        tex, board_to_tex, tex_outline = self.texture(self.level_for(T_target_in_cam))
        M = board_to_tex @ np.linalg.inv(H)  # normalised image (x, y, 1) -> texture
        outline = np.column_stack([tex_outline, np.zeros(4)]) @ R.T + t
        hs, ws = self._rays.shape[:2]
        if np.all(outline[:, 2] > _MIN_DEPTH_M):
            q = outline[:, :2] / outline[:, 2:3]
            cols = np.flatnonzero((self._col_x[1] >= q[:, 0].min()) & (self._col_x[0] <= q[:, 0].max()))
            rows = np.flatnonzero((self._row_y[1] >= q[:, 1].min()) & (self._row_y[0] <= q[:, 1].max()))
            if cols.size == 0 or rows.size == 0:
                return self._bg_ss.copy()
            r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            tex_xy = cv2.perspectiveTransform(self._rays[r0:r1, c0:c1], M)
        elif np.all(outline[:, 2] <= _MIN_DEPTH_M):
            return self._bg_ss.copy()  # the whole board is behind the camera
        else:  # the board plane crosses the camera: rays that meet it behind must miss
            r0, r1, c0, c1 = 0, hs, 0, ws
            tex_xy = cv2.perspectiveTransform(self._rays, M)
            w = self._rays[..., 0] * M[2, 0] + self._rays[..., 1] * M[2, 1] + M[2, 2]
            tex_xy[w <= 0] = -1e6
        out = self._bg_ss.copy()
        roi = out[r0:r1, c0:c1].copy()
        cv2.remap(tex, tex_xy, None, cv2.INTER_LINEAR, dst=roi, borderMode=cv2.BORDER_TRANSPARENT)
        out[r0:r1, c0:c1] = roi
        if self._invalid_idx.size:
            out.reshape(-1)[self._invalid_idx] = 0
        return out

    def _downsample(self, img_ss: np.ndarray) -> np.ndarray:
        if self.supersampling == 1:
            return img_ss
        return cv2.resize(img_ss, self.size, interpolation=cv2.INTER_AREA)
