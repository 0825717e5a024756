"""A generated image set for tests and benchmarks: no downloads, drawn by this committed generator.

Each class is a kind of pattern on a noisy, randomly tinted background, with random
position, size, colour and contrast, written as PNGs in the one-sub-folder-per-class layout
(``ROOT/<class>/<class>_0000.png``). The classes differ in shape and texture, not in colour,
so a small CNN learns them in 2-3 epochs at 32x32 while a colour histogram does not.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rpa_cnn.errors import CnnError

KINDS = ("circle", "square", "stripes", "checker", "triangle", "cross")


def _background(rng: np.random.Generator, size: int) -> np.ndarray:
    base = rng.uniform(20, 110, 3)
    img = np.empty((size, size, 3), np.float32)
    img[:] = base
    img += rng.normal(0, 12, (size, size, 3))
    # a smooth illumination gradient
    g = np.linspace(-1, 1, size, dtype=np.float32)
    d = rng.uniform(-20, 20, 2)
    img += (d[0] * g[None, :, None] + d[1] * g[:, None, None])
    return img


def _colour(rng: np.random.Generator, bg: np.ndarray) -> np.ndarray:
    """A colour clearly brighter than the background (the pattern is always light on dark)."""
    return np.clip(bg.reshape(-1, 3).mean(0) + rng.uniform(90, 140) + rng.normal(0, 20, 3), 0, 255)


def draw(kind: str, rng: np.random.Generator, size: int = 32) -> np.ndarray:
    """One BGR uint8 image of ``kind`` (one of KINDS)."""
    import cv2

    if kind not in KINDS:
        raise CnnError(f"synthetic: unknown class kind {kind!r}; known: {', '.join(KINDS)}")
    img = _background(rng, size)
    col = tuple(float(c) for c in _colour(rng, img))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    cx, cy = rng.uniform(0.35, 0.65, 2) * size
    r = rng.uniform(0.2, 0.32) * size
    if kind == "circle":
        mask = ((xx - cx) ** 2 + (yy - cy) ** 2) <= r * r
    elif kind == "square":
        a = rng.uniform(0, np.pi / 2)
        u = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
        v = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
        mask = (np.abs(u) <= r * 0.85) & (np.abs(v) <= r * 0.85)
    elif kind == "triangle":
        a = rng.uniform(0, 2 * np.pi)
        pts = np.array([[cx + r * 1.2 * np.cos(a + k * 2 * np.pi / 3), cy + r * 1.2 * np.sin(a + k * 2 * np.pi / 3)]
                        for k in range(3)], np.int32)
        m = np.zeros((size, size), np.uint8)
        cv2.fillConvexPoly(m, pts, 1)
        mask = m.astype(bool)
    elif kind == "cross":
        a = rng.uniform(0, np.pi / 2)
        u = (xx - cx) * np.cos(a) + (yy - cy) * np.sin(a)
        v = -(xx - cx) * np.sin(a) + (yy - cy) * np.cos(a)
        w = r * 0.3
        mask = ((np.abs(u) <= w) & (np.abs(v) <= r)) | ((np.abs(v) <= w) & (np.abs(u) <= r))
    elif kind == "stripes":
        a = rng.uniform(0, np.pi)
        period = rng.uniform(0.18, 0.3) * size
        ph = rng.uniform(0, 2 * np.pi)
        mask = np.sin(2 * np.pi * (xx * np.cos(a) + yy * np.sin(a)) / period + ph) > 0
    else:  # checker
        a = rng.uniform(0, np.pi / 2)
        period = rng.uniform(0.18, 0.3) * size
        u = (xx * np.cos(a) + yy * np.sin(a)) / period
        v = (-xx * np.sin(a) + yy * np.cos(a)) / period
        mask = (np.floor(u) + np.floor(v)) % 2 == 0
    img[mask] = img[mask] * 0.15 + np.array(col, np.float32) * 0.85
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 0.8))
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)


def make_dataset(root: str | os.PathLike, classes: Sequence[str] = ("circle", "stripes"), per_class: int = 60,
                 size: int = 40, seed: int = 0, corrupt_per_class: int = 0, fmt: str = "png") -> Path:
    """Write ``per_class`` generated images of each class kind under ``root/<class>/``; return root.

    ``corrupt_per_class`` extra files per class hold garbage bytes (for the skip-and-report tests).
    """
    import cv2

    if per_class < 0 or size < 8:
        raise CnnError(f"synthetic: per_class must be >= 0 and size >= 8, got {per_class}, {size}")
    root = Path(root)
    rng = np.random.default_rng(seed)
    for name in classes:
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        for i in range(per_class):
            img = draw(name, rng, size)
            if not cv2.imwrite(str(d / f"{name}_{i:04d}.{fmt}"), img):
                raise CnnError(f"synthetic: could not write {d / f'{name}_{i:04d}.{fmt}'}")
        for j in range(corrupt_per_class):
            (d / f"{name}_corrupt_{j:02d}.jpg").write_bytes(rng.integers(0, 256, 200, dtype=np.uint8).tobytes())
    return root


GRATING_KINDS = ("bars", "checks", "flat")


def grating(cycles: int, rng: np.random.Generator, size: int = 64, supersample: int = 4,
            kind: str = "bars") -> np.ndarray:
    """A BGR uint8 square-wave pattern with exactly ``cycles`` bar pairs across the ``size`` px frame.

    The whole frame is the target (critical dimension ``size`` px). ``kind``: ``bars`` (vertical
    bars), ``checks`` (a checkerboard, ``cycles`` pairs along both axes) or ``flat`` (no pattern:
    the background of a detection task, same mean brightness). Random phase, contrast and
    brightness, a little noise; drawn ``supersample`` times finer and area-averaged down, so the
    edges are not aliased at full resolution. Classes of k and k+1 cycles differ only in the
    bars' spatial frequency (the sampling-theory test of rpa_cnn.n50).
    """
    import cv2

    if kind not in GRATING_KINDS:
        raise CnnError(f"synthetic: unknown grating kind {kind!r}; known: {', '.join(GRATING_KINDS)}")
    if cycles < 1 or size < 8:
        raise CnnError(f"synthetic: grating needs cycles >= 1 and size >= 8, got {cycles}, {size}")
    n = size * supersample
    x = (np.arange(n) + 0.5) / n
    sx = np.sign(np.sin(2 * np.pi * (cycles * x + rng.uniform())))
    if kind == "bars":
        pattern = np.repeat(sx[None, :], n, 0)
    elif kind == "checks":
        sy = np.sign(np.sin(2 * np.pi * (cycles * x + rng.uniform())))
        pattern = sy[:, None] * sx[None, :]
    else:
        pattern = np.zeros((n, n))
    contrast = rng.uniform(60, 110)
    mean = rng.uniform(90, 160)
    img = (mean + contrast * 0.5 * pattern).astype(np.float32)
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    img = img + rng.normal(0, 3, img.shape)
    g = np.clip(img, 0, 255).astype(np.uint8)
    return np.repeat(g[:, :, None], 3, 2)
