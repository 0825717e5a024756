"""Datasets for the CNN: discovery, a seeded split, a decode cache, augmentation and batches.

Layouts found by :func:`find_dataset` (class names are folder names, sorted):

* ``ROOT/<class>/**/*.jpg``: one sub-folder per class (ImageFolder), split by seed;
* ``ROOT/PetImages/Cat|Dog``: Kaggle's cats vs dogs (a lone wrapper folder is entered);
* ``ROOT/train/<class>`` + ``ROOT/validation/<class>`` (or ``val/``): an explicit split;
* ``val_dir=``: training classes under ROOT, validation classes under ``val_dir``.

Images are decoded once per (size, channels) with OpenCV (BGR, or mono), resized with
``cv2.INTER_AREA`` straight to the square input size (as :mod:`rpa_cnn.infer` does), and
kept as ONE uint8 array ``[N, H, W, C]``; an epoch never decodes again. Unreadable files are
skipped, counted and reported (``split.skipped``), never fatal.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rpa_cnn.errors import CnnError

IMAGE_EXTS = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pbm"})
VAL_NAMES = ("validation", "val", "valid")


@dataclass(frozen=True)
class Sample:
    path: str
    label: int


@dataclass
class Skipped:
    path: str
    reason: str


class ImageCache:
    """Decoded, resized images keyed by path, one uint8 array per (size, channels)."""

    def __init__(self) -> None:
        self._store: dict[tuple[int, int], tuple[dict[str, int], np.ndarray]] = {}
        self.failed: dict[str, str] = {}

    def get(self, paths: Sequence[str], size: int, channels: int, threads: int = 1,
            progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(images [n_ok, size, size, channels] uint8, ok mask [len(paths)]) for ``paths``."""
        key = (int(size), int(channels))
        index, arr = self._store.get(key, ({}, np.zeros((0, size, size, channels), np.uint8)))
        todo = [p for p in dict.fromkeys(paths) if p not in index and p not in self.failed]
        if todo:
            new = np.empty((len(todo), size, size, channels), np.uint8)
            ok = np.zeros(len(todo), bool)

            def work(i: int) -> None:
                img, why = decode(todo[i], size, channels)
                if img is None:
                    self.failed[todo[i]] = why
                else:
                    new[i] = img
                    ok[i] = True

            it = range(len(todo))
            bar = None
            if progress and len(todo) > 200:
                from tqdm import tqdm
                bar = tqdm(total=len(todo), desc="decode", unit="img", leave=False)
            if threads > 1:
                with ThreadPoolExecutor(threads) as ex:
                    for _ in ex.map(work, it):
                        if bar is not None:
                            bar.update()
            else:
                for i in it:
                    work(i)
                    if bar is not None:
                        bar.update()
            if bar is not None:
                bar.close()
            index = dict(index)
            base = len(arr)
            kept = [p for p, o in zip(todo, ok, strict=True) if o]
            index.update({p: base + j for j, p in enumerate(kept)})
            arr = np.concatenate([arr, new[ok]]) if base else np.ascontiguousarray(new[ok])
            self._store[key] = (index, arr)
        mask = np.array([p in index for p in paths], bool)
        rows = np.array([index[p] for p, m in zip(paths, mask, strict=True) if m], np.int64)
        return arr[rows], mask


def decode(path: str, size: int, channels: int) -> tuple[np.ndarray | None, str]:
    """One file decoded (BGR or mono) and resized to size x size with INTER_AREA, or (None, why)."""
    import cv2

    try:
        buf = np.fromfile(path, np.uint8)
    except OSError as exc:
        return None, f"unreadable ({exc.strerror or exc})"
    if buf.size == 0:
        return None, "empty file"
    flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
    try:
        img = cv2.imdecode(buf, flag)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        return None, "not a decodable image"
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
    if img.ndim == 2:
        img = img[:, :, None]
    return img, ""


def _list_images(d: Path) -> list[str]:
    out = []
    for dirpath, dirnames, filenames in os.walk(d):
        dirnames.sort()
        for f in sorted(filenames):
            if os.path.splitext(f)[1].lower() in IMAGE_EXTS:
                out.append(os.path.join(dirpath, f))
    return out


def _class_dirs(root: Path) -> dict[str, list[str]]:
    """{class name: image paths} for ROOT/<class>/..., entering lone wrapper folders (PetImages)."""
    if not root.is_dir():
        raise CnnError(f"dataset folder {root} does not exist or is not a folder")
    for _ in range(3):
        subs = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
        loose = [p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS]
        if len(subs) == 1 and not loose:
            inner = subs[0]
            inner_subs = [p for p in inner.iterdir() if p.is_dir() and not p.name.startswith(".")]
            inner_loose = [p for p in inner.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS]
            if inner_subs and not inner_loose:  # a wrapper such as PetImages/
                root = inner
                continue
        break
    classes = {p.name: _list_images(p) for p in subs}
    return {k: v for k, v in classes.items() if v} or classes


@dataclass
class DatasetSplit:
    """Classes (sorted names, index = label), training and validation samples, skipped files."""

    classes: list[str]
    train: list[Sample]
    val: list[Sample]
    skipped: list[Skipped] = field(default_factory=list)
    root: str = ""
    cache: ImageCache = field(default_factory=ImageCache, repr=False)

    def counts(self) -> dict[str, dict[str, int]]:
        out = {}
        for name, samples in (("train", self.train), ("val", self.val)):
            c = np.bincount([s.label for s in samples], minlength=len(self.classes))
            out[name] = {cls: int(n) for cls, n in zip(self.classes, c, strict=True)}
        return out

    def limit(self, max_per_class: int | None, seed: int = 0) -> DatasetSplit:
        """The same split with at most ``max_per_class`` TRAINING images per class (validation unchanged).

        Shares the decode cache, so the data-size study decodes each file once.
        """
        if max_per_class is None:
            return self
        if max_per_class < 1:
            raise CnnError(f"max_per_class must be at least 1, got {max_per_class}")
        rng = np.random.default_rng(seed)
        train = []
        for k in range(len(self.classes)):
            mine = [s for s in self.train if s.label == k]
            if len(mine) > max_per_class:
                keep = sorted(rng.choice(len(mine), max_per_class, replace=False))
                mine = [mine[i] for i in keep]
            train += mine
        return DatasetSplit(self.classes, train, list(self.val), list(self.skipped), self.root, self.cache)

    def arrays(self, which: str, size: int, channels: int = 3, threads: int = 1,
               progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(images uint8 [N, size, size, channels], labels int64 [N]) of ``which`` ("train"/"val").

        Files that fail to decode are dropped here and recorded in ``skipped`` (once each).
        """
        samples = self.train if which == "train" else self.val
        paths = [s.path for s in samples]
        x, ok = self.cache.get(paths, size, channels, threads=threads, progress=progress)
        seen = {s.path for s in self.skipped}
        for s, good in zip(samples, ok, strict=True):
            if not good and s.path not in seen:
                self.skipped.append(Skipped(s.path, self.cache.failed.get(s.path, "unreadable")))
                seen.add(s.path)
        y = np.array([s.label for s, good in zip(samples, ok, strict=True) if good], np.int64)
        return x, y

    def check_usable(self, x_train_labels: np.ndarray, x_val_labels: np.ndarray) -> None:
        """CnnError when decoding left a class without training images or nothing to validate on."""
        n = np.bincount(x_train_labels, minlength=len(self.classes))
        empty = [c for c, k in zip(self.classes, n, strict=True) if k == 0]
        if empty:
            raise CnnError(f"dataset {self.root}: no readable training images for class(es) {', '.join(empty)} "
                           f"({len(self.skipped)} file(s) skipped as unreadable)")
        if len(x_val_labels) == 0:
            raise CnnError(f"dataset {self.root}: no readable validation images "
                           f"({len(self.skipped)} file(s) skipped as unreadable)")

    def report(self) -> str:
        c = self.counts()
        parts = [f"{len(self.classes)} classes ({', '.join(self.classes)})",
                 f"train {sum(c['train'].values())}", f"val {sum(c['val'].values())}"]
        if self.skipped:
            parts.append(f"skipped {len(self.skipped)} unreadable file(s), e.g. {self.skipped[0].path} "
                         f"({self.skipped[0].reason})")
        return ", ".join(parts)


def _explicit_split(names: list[str], train_classes: dict[str, list[str]], tdir: Path,
                    vdir: Path) -> tuple[list[Sample], list[Sample]]:
    """(train, val) samples from a training and a validation tree with the same classes."""
    val_classes = _class_dirs(vdir)
    if set(val_classes) != set(names):
        raise CnnError(f"validation folder {vdir} has classes {sorted(val_classes)} but training folder "
                       f"{tdir} has {names}; they must match")
    train: list[Sample] = []
    val: list[Sample] = []
    for k, name in enumerate(names):
        train += [Sample(p, k) for p in train_classes[name]]
        if not val_classes[name]:
            raise CnnError(f"validation folder {vdir}: class {name} has no images")
        val += [Sample(p, k) for p in val_classes[name]]
    return train, val


def _stratified_split(names: list[str], train_classes: dict[str, list[str]], tdir: Path, val_fraction: float,
                      seed: int) -> tuple[list[Sample], list[Sample]]:
    """(train, val) samples: each class shuffled with ``seed``, its first ``round(n * val_fraction)``
    images (at least 1, at most n - 1) to validation."""
    train: list[Sample] = []
    val: list[Sample] = []
    rng = np.random.default_rng(seed)
    for k, name in enumerate(names):
        files = train_classes[name]
        if len(files) < 2:
            raise CnnError(f"dataset {tdir}: class {name} has {len(files)} image(s); at least 2 are needed "
                           f"to put one in training and one in validation")
        order = rng.permutation(len(files))
        n_val = min(len(files) - 1, max(1, round(len(files) * val_fraction)))
        val += [Sample(files[i], k) for i in sorted(order[:n_val])]
        train += [Sample(files[i], k) for i in sorted(order[n_val:])]
    return train, val


def find_dataset(path: str | os.PathLike, val_dir: str | os.PathLike | None = None, val_fraction: float = 0.2,
                 seed: int = 0, max_per_class: int | None = None) -> DatasetSplit:
    """Find the classes and images under ``path`` and split them (see the module doc for layouts).

    Without an explicit validation tree, each class is shuffled with ``seed`` and its first
    ``round(n * val_fraction)`` images (at least 1) go to validation: deterministic and
    stratified. ``max_per_class`` limits the TRAINING images per class after the split, so
    the validation set stays the same across data sizes.
    """
    root = Path(path).expanduser()
    if not root.exists():
        raise CnnError(f"dataset folder {root} does not exist")
    if not root.is_dir():
        raise CnnError(f"dataset path {root} is not a folder")
    if not 0.0 < float(val_fraction) < 1.0 and val_dir is None:
        raise CnnError(f"val_fraction must be between 0 and 1, got {val_fraction}")
    vdir: Path | None = Path(val_dir).expanduser() if val_dir is not None else None
    tdir = root
    if vdir is None and (root / "train").is_dir():
        for name in VAL_NAMES:
            if (root / name).is_dir():
                tdir, vdir = root / "train", root / name
                break
    train_classes = _class_dirs(tdir)
    _check_classes(train_classes, tdir)
    names = sorted(train_classes)
    if vdir is not None:
        train, val = _explicit_split(names, train_classes, tdir, vdir)
    else:
        train, val = _stratified_split(names, train_classes, tdir, val_fraction, seed)
    split = DatasetSplit(names, train, val, [], str(root))
    return split.limit(max_per_class, seed)


def _check_classes(classes: dict[str, list[str]], where: Path) -> None:
    with_images = {k: v for k, v in classes.items() if v}
    if not classes:
        raise CnnError(f"dataset {where} is empty: expected one sub-folder of images per class "
                       f"(e.g. {where}/cat/*.jpg, {where}/dog/*.jpg)")
    if not with_images:
        raise CnnError(f"dataset {where}: the class folders ({', '.join(sorted(classes))}) contain no images "
                       f"({', '.join(sorted(IMAGE_EXTS))})")
    if len(with_images) < 2:
        empty = sorted(p.name for p in where.iterdir() if p.is_dir() and not p.name.startswith(".")
                       and p.name not in with_images) if where.is_dir() else []
        why = (f"; folder(s) {', '.join(empty)} hold no images ({', '.join(sorted(IMAGE_EXTS))})" if empty else "")
        raise CnnError(f"dataset {where} has a single class with images ({next(iter(with_images))}){why}; a "
                       f"classifier needs at least 2 class folders of images")


@dataclass
class Augment:
    """Random affine augmentation, one ``cv2.warpAffine`` per image with a combined matrix.

    ``rotation_deg``: uniform +-; ``shift``: fraction of the size, uniform +- in x and y;
    ``zoom``: scale uniform in [1 - zoom, 1 + zoom]; ``shear``: degrees, uniform +-;
    ``flip``: horizontal flip with probability 1/2. Borders are reflected.
    """

    rotation_deg: float = 15.0
    shift: float = 0.1
    zoom: float = 0.1
    shear: float = 5.0
    flip: bool = True

    @classmethod
    def from_dict(cls, d: dict | None) -> Augment:
        d = dict(d or {})
        known = {"rotation_deg", "shift", "zoom", "shear", "flip"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise CnnError(f"augment: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        try:
            a = cls(**{k: (bool(v) if k == "flip" else float(v)) for k, v in d.items()})
        except (TypeError, ValueError):
            raise CnnError(f"augment: bad value in {d}") from None
        if a.rotation_deg < 0 or a.shift < 0 or not 0 <= a.zoom < 1 or a.shear < 0:
            raise CnnError(f"augment: values must be non-negative (zoom < 1), got {d}")
        return a

    def matrices(self, n: int, size: int, rng: np.random.Generator) -> np.ndarray:
        """n random 2x3 affine matrices about the image centre, vectorised."""
        rot = np.deg2rad(rng.uniform(-self.rotation_deg, self.rotation_deg, n))
        sh = np.deg2rad(rng.uniform(-self.shear, self.shear, n))
        sc = rng.uniform(1 - self.zoom, 1 + self.zoom, n)
        tx, ty = (rng.uniform(-self.shift, self.shift, (2, n)) * size)
        fl = np.where(rng.random(n) < 0.5, -1.0, 1.0) if self.flip else np.ones(n)
        c, s = np.cos(rot), np.sin(rot)
        # A = R(rot) @ Shear(sh) @ diag(sc * flip, sc)
        t = np.tan(sh)
        a00 = c * sc * fl
        a01 = (c * t - s) * sc
        a10 = s * sc * fl
        a11 = (s * t + c) * sc
        m = np.empty((n, 2, 3))
        m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = a00, a01, a10, a11
        ctr = (size - 1) / 2.0
        m[:, 0, 2] = ctr - a00 * ctr - a01 * ctr + tx
        m[:, 1, 2] = ctr - a10 * ctr - a11 * ctr + ty
        return m

    def __call__(self, images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Augmented copy of a uint8 batch [N, H, W, C] (H == W)."""
        import cv2

        n, h, w = images.shape[:3]
        mats = self.matrices(n, h, rng)
        out = np.empty_like(images)
        for i in range(n):
            r = cv2.warpAffine(images[i], mats[i], (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
            out[i] = r.reshape(out[i].shape)
        return out


def to_tensor(images: np.ndarray, mean: Sequence[float], std: Sequence[float]):
    """uint8 [N, H, W, C] -> float32 torch [N, C, H, W] of (x / 255 - mean) / std."""
    import torch

    scale = (1.0 / (255.0 * np.asarray(std, np.float32))).astype(np.float32)
    shift = (np.asarray(mean, np.float32) / np.asarray(std, np.float32)).astype(np.float32)
    x = images.astype(np.float32) * scale - shift
    return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))


def channel_stats(images: np.ndarray) -> tuple[list[float], list[float]]:
    """Per-channel mean and std of x / 255 over a uint8 [N, H, W, C] array (std floored at 1e-3)."""
    c = images.shape[-1]
    flat = images.reshape(-1, c)
    step = max(1, len(flat) // 2_000_000)
    f = flat[::step].astype(np.float64) / 255.0
    return f.mean(0).tolist(), np.maximum(f.std(0), 1e-3).tolist()


def batches(x: np.ndarray, y: np.ndarray, batch_size: int, rng: np.random.Generator | None = None,
            n_batches: int | None = None) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Shuffled (if rng) mini-batches; with ``n_batches``, full batches from a stream of reshuffled passes."""
    n = len(x)
    if n_batches is None:
        order = rng.permutation(n) if rng is not None else np.arange(n)
        for i in range(0, n, batch_size):
            idx = order[i:i + batch_size]
            yield x[idx], y[idx]
        return
    buf = np.zeros(0, np.int64)
    for _ in range(n_batches):
        while len(buf) < min(batch_size, n):
            buf = np.concatenate([buf, rng.permutation(n) if rng is not None else np.arange(n)])
        idx, buf = buf[:batch_size], buf[batch_size:]
        yield x[idx], y[idx]


def set_threads(threads: int) -> None:
    """torch (and OpenCV) intra-op threads; 1 by default: 2 threads collapse under load (issue 11)."""
    import cv2
    import torch

    if threads < 1:
        raise CnnError(f"threads must be at least 1, got {threads}")
    torch.set_num_threads(int(threads))
    cv2.setNumThreads(int(threads))
