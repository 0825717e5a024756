"""Frames without a board that are expensive for a chessboard search (benchmark and tests).

- ``noise``: uniform random noise (every pixel 0..255);
- ``checker<N>``: a random binary checker of N-pixel cells (dense X junctions);
- ``gravel``: random noise blurred to 2-3 pixel grains, contrast stretched;
- ``photo_*``: real photos from the shared OpenCV data set (``opencv_calib``), tiled and
  scaled to fill the frame: the tree video, the detector's negative images, the circle
  grids, ChArUco photos and pieces of the 9 x 6 calibration-board photos (cut in 3 x 3 and
  shuffled: clutter made of board parts, never a whole 7 x 5 board). Missing files are skipped, so without the data set
  only the synthetic frames remain.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

RESOLUTIONS = {"720p": (1280, 720), "1080p": (1920, 1080), "1440p": (2560, 1440)}


def data_dir() -> Path | None:
    """The shared ``opencv_calib`` folder, or None."""
    env = os.environ.get("RPA_SHARED_DATA")
    roots = [Path(env)] if env else []
    here = Path(__file__).resolve()
    roots += [p / "shared" / "data" for p in here.parents] + [Path("/work/shared/data")]
    for r in roots:
        d = r / "opencv_calib" if (r / "opencv_calib").is_dir() else r
        if (d / "samples_data").is_dir():
            return d
    return None


def noise(w: int, h: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)


def checker(w: int, h: int, cell: int = 3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = (rng.integers(0, 2, (h // cell + 1, w // cell + 1)) * 200 + 30).astype(np.uint8)
    return cv2.resize(c, None, fx=cell, fy=cell, interpolation=cv2.INTER_NEAREST)[:h, :w].copy()


def gravel(w: int, h: int, seed: int = 0) -> np.ndarray:
    f = cv2.GaussianBlur(np.random.default_rng(seed).standard_normal((h, w)).astype(np.float32), (0, 0), 1.2)
    return np.clip(128 + 60 * f / max(float(f.std()), 1e-6), 0, 255).astype(np.uint8)


def tile(images: list[np.ndarray], w: int, h: int, tile_h: int) -> np.ndarray:
    """Fill a ``w`` x ``h`` frame with ``images`` scaled to ``tile_h`` rows, row by row, cycling."""
    out = np.zeros((h, w), np.uint8)
    k, y = 0, 0
    while y < h:
        x = 0
        while x < w:
            im = images[k % len(images)]
            k += 1
            s = tile_h / im.shape[0]
            im = cv2.resize(im, (max(1, round(im.shape[1] * s)), tile_h), interpolation=cv2.INTER_AREA
                            if s < 1 else cv2.INTER_LINEAR)
            part = im[:h - y, :w - x]
            out[y:y + part.shape[0], x:x + part.shape[1]] = part
            x += part.shape[1]
        y += tile_h
    return out


def _read(paths: list[Path]) -> list[np.ndarray]:
    out = []
    for p in paths:
        im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if im is not None:
            out.append(im)
    return out


def _pieces(images: list[np.ndarray], k: int = 3) -> list[np.ndarray]:
    """Each image cut into k x k pieces, shuffled: a board photo becomes clutter with no whole board."""
    out = []
    for im in images:
        h, w = im.shape[:2]
        out += [im[i * h // k:(i + 1) * h // k, j * w // k:(j + 1) * w // k] for i in range(k) for j in range(k)]
    order = np.random.default_rng(7).permutation(len(out))
    return [out[i] for i in order]


def _tree_frames(d: Path, n: int = 4) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(d / "samples_data" / "tree.avi"))
    frames = []
    k = 0
    while cap.isOpened() and len(frames) < n:
        ok, f = cap.read()
        if not ok:
            break
        if k % 15 == 0:
            frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
        k += 1
    cap.release()
    return frames


def photo_sets(d: Path | None = None) -> dict[str, list[np.ndarray]]:
    """Named lists of real grey photos (none when the data set is missing)."""
    d = data_dir() if d is None else d
    if d is None:
        return {}
    extra = d / "opencv_extra_cameracalibration"
    sets = {
        "photo_tree": _tree_frames(d),
        "photo_negatives": _read(sorted(extra.glob("negative_*.png"))),
        "photo_circles": _read(sorted((extra / "circles").glob("circles[0-9].png"))
                               + sorted((extra / "asymmetric_circles").glob("acircles*.png"))),
        "photo_charuco": _read(sorted((d / "charuco").glob("img_0*.jpg"))),
        "photo_boards_9x6": _pieces(_read(sorted((d / "samples_data").glob("left0*.jpg")))),
    }
    return {k: v for k, v in sets.items() if v}


def frames(w: int, h: int, photos: dict[str, list[np.ndarray]] | None = None,
           seed: int = 0) -> Iterator[tuple[str, np.ndarray]]:
    """(name, 8-bit grey ``h`` x ``w`` frame) for each adversarial kind."""
    yield "noise", noise(w, h, seed)
    for cell in (2, 3, 5):
        yield f"checker{cell}", checker(w, h, cell, seed)
    yield "gravel", gravel(w, h, seed)
    photos = photo_sets() if photos is None else photos
    for name, ims in photos.items():
        # a photo scaled up to fill the frame, and tiles of a few photos (denser clutter)
        yield f"{name}_full", tile(ims[:1], w, h, h)
        yield f"{name}_tiled", tile(ims, w, h, max(120, h // 3))
