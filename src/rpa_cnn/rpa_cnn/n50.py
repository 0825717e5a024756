"""The CNN's own Johnson criteria: P(correct) against cycles on target, and the N50 per task.

Thesis future work 7.2.1: the cycles a CNN needs per task may differ from a human observer's
(N50 0.75 / 3 / 6). This measures them for a trained model and writes a criteria set that
rpa_sensor_quality serves like its shipped ones (``cnn:<model>``).

Method, per image of a labelled set whose target critical dimension ``d_c`` (pixels) is known
(declared for the set, or per image from a bounding box, d_c = sqrt(w h) as Eq 4.5):

1. **Degrade** to N cycles: area-downsample (``cv2.INTER_AREA``) so d_c covers 2N pixels,
   then resample to the model's input (bilinear up, area down). At or above the model's own
   resolution (``n_cap``: d_c in model-input pixels / 2) the image goes in as the model
   normally sees it. The N used in the fit is the one the model actually got, after rounding
   to whole pixels and the cap.
2. **Tasks**: each task is a forced choice between alternatives, each a group of classes
   (detection: target classes vs background; recognition: between classes; identification:
   within a class). The prediction is the alternative holding the best-scoring of the task's
   classes; an image counts for the tasks whose classes include its label, and each task uses
   the same number of images per alternative (a seeded subsample), so a guess is right 1/m of
   the time whatever its bias.
3. **Fit**: P(N) = P_chance + (1 - P_chance) TTPF(N; N50), TTPF = Eq 4.8, P_chance = 1/m for m
   alternatives (forced choice: a guess is right 1/m of the time). N50 by maximum likelihood
   (binomial per trial, a log-spaced scan then golden-section refinement). The interval is a
   percentile bootstrap over images; goodness of fit is the deviance over the grid points
   against chi-square with (points - 1) degrees of freedom. The N50 written to the criteria
   file is the TTPF's, i.e. the chance-corrected value, the same convention as the human N50.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rpa_cnn.errors import CnnError

HUMAN_CRITERIA = "thesis"
MIN_POINTS, MAX_POINTS = 3, 200
MAX_BOOTSTRAP = 10_000
N50_SCAN = 600  # log-spaced N50 candidates in the scan (bootstrap resolution before refinement)
_TASK_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
FORCED_CHOICE_NOTE = ("forced choice: P = P_chance + (1 - P_chance) * TTPF(N; N50), P_chance = 1 / alternatives "
                      "(each task uses the same number of images per alternative, so any guess is right 1/m of "
                      "the time); the N50 reported and served is the TTPF's (chance-corrected), as for the "
                      "human N50")
ASSUMPTIONS = ("area downsampling (cv2.INTER_AREA) stands in for the optics: no lens blur, sensor MTF or noise "
               "beyond what the images hold; the target's critical dimension is what the model sees (the image is "
               "scaled so d_c covers 2N pixels, then resampled to the model input)")


# ---- tasks -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """A forced choice between ``alternatives`` (each a tuple of class names)."""

    name: str
    alternatives: tuple[tuple[str, ...], ...]

    @property
    def chance(self) -> float:
        return 1.0 / len(self.alternatives)

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(c for alt in self.alternatives for c in alt)

    def describe(self) -> str:
        return " | ".join("+".join(a) for a in self.alternatives)


def make_task(name: str, alternatives: Sequence[Sequence[str] | str], classes: Sequence[str]) -> Task:
    """Validate a task against the model's classes: >= 2 alternatives, known classes, none twice."""
    if not isinstance(name, str) or not _TASK_NAME.fullmatch(name):
        raise CnnError(f"task name must be letters, digits, '_' or '-' (at most 32, starting with a letter), "
                       f"got {str(name)[:40]!r}")
    alts = []
    for a in alternatives:
        group = (a,) if isinstance(a, str) else tuple(a)
        group = tuple(str(c).strip() for c in group if str(c).strip())
        if not group:
            raise CnnError(f"task {name}: an alternative has no class")
        alts.append(group)
    if len(alts) < 2:
        raise CnnError(f"task {name}: a forced choice needs at least 2 alternatives, got {len(alts)}")
    seen: set[str] = set()
    for c in (c for g in alts for c in g):
        if c not in classes:
            raise CnnError(f"task {name}: class {c!r} is not one of the model's classes ({', '.join(classes)})")
        if c in seen:
            raise CnnError(f"task {name}: class {c!r} is in more than one alternative")
        seen.add(c)
    return Task(name, tuple(alts))


def parse_task(spec: str, classes: Sequence[str]) -> Task:
    """``NAME:A+B|C|D``: alternatives separated by ``|``, classes joined into one by ``+``."""
    if ":" not in spec:
        raise CnnError(f"task {spec[:60]!r}: expected NAME:CLASS|CLASS (e.g. detection:bird+plane|background)")
    name, rest = spec.split(":", 1)
    return make_task(name.strip(), [a.split("+") for a in rest.split("|")], classes)


def load_tasks(path: str | os.PathLike, classes: Sequence[str]) -> list[Task]:
    """A YAML/JSON mapping ``task: [[classes of alternative 1], [alternative 2], ...]`` (a bare name = 1 class)."""
    p = Path(path)
    if not p.is_file():
        raise CnnError(f"task file {p} does not exist")
    try:
        if p.suffix.lower() == ".json":
            d = json.loads(p.read_text())
        else:
            import yaml

            d = yaml.safe_load(p.read_text())
    except Exception as exc:
        raise CnnError(f"task file {p}: cannot parse it ({str(exc).splitlines()[0][:200]})") from None
    if not isinstance(d, dict) or not d:
        raise CnnError(f"task file {p}: expected a mapping task -> list of alternatives")
    out = []
    for name, alts in d.items():
        if not isinstance(alts, list):
            raise CnnError(f"task file {p}: task {name} must list its alternatives")
        out.append(make_task(str(name), alts, classes))
    return out


def default_tasks(classes: Sequence[str]) -> list[Task]:
    """Without a mapping: one ``recognition`` task, every class its own alternative."""
    return [make_task("recognition", list(classes), classes)]


# ---- the labelled set ------------------------------------------------------------------
@dataclass(frozen=True)
class Item:
    path: str
    label: str
    critical_px: float  # d_c of the target in the original image, pixels


def load_set(data: str | os.PathLike, critical_px: float | None = None, sizes: str | os.PathLike | None = None,
             max_per_class: int | None = None) -> list[Item]:
    """``DATA/<class>/*`` images with their target size: ``critical_px`` for all, or a sizes CSV.

    The CSV (default ``DATA/sizes.csv`` when present) has a ``path`` column (relative to DATA)
    and either ``critical_px`` or a bounding box ``w``, ``h`` (d_c = sqrt(w h), Eq 4.5).
    """
    from rpa_cnn.data import _class_dirs

    root = Path(data).expanduser()
    classes = _class_dirs(root)
    if not classes or not any(classes.values()):
        raise CnnError(f"labelled set {root}: no images in class sub-folders")
    if sizes is None and (root / "sizes.csv").is_file():
        sizes = root / "sizes.csv"
    if critical_px is not None and sizes is not None:
        raise CnnError("give --critical-px or a sizes file, not both")
    table: dict[str, float] = {}
    if critical_px is not None:
        if not (math.isfinite(critical_px) and critical_px > 0):
            raise CnnError(f"--critical-px must be a positive number of pixels, got {critical_px}")
    elif sizes is not None:
        table = _read_sizes(Path(sizes), root)
    else:
        raise CnnError(f"labelled set {root} has no target sizes: declare the critical dimension for the set "
                       "(--critical-px PX) or per image (a sizes.csv with path and critical_px, or w and h of "
                       "the bounding box)")
    items = []
    missing = []
    for label, paths in classes.items():
        for p in paths[:max_per_class] if max_per_class else paths:
            if critical_px is not None:
                items.append(Item(p, label, float(critical_px)))
                continue
            key = _key(Path(p), root)
            if key not in table:
                missing.append(key)
            else:
                items.append(Item(p, label, table[key]))
    if missing:
        raise CnnError(f"sizes file: {len(missing)} image(s) have no size, e.g. {missing[0]}; every image needs one")
    return items


def _key(p: Path, root: Path) -> str:
    return p.resolve().relative_to(root.resolve()).as_posix()


def _read_sizes(path: Path, root: Path) -> dict[str, float]:
    if not path.is_file():
        raise CnnError(f"sizes file {path} does not exist")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise CnnError(f"sizes file {path} is empty")
    cols = set(rows[0])
    if "path" not in cols or not ({"critical_px"} <= cols or {"w", "h"} <= cols):
        raise CnnError(f"sizes file {path}: needs columns path and critical_px (or w and h), got {', '.join(cols)}")
    out = {}
    for i, r in enumerate(rows, 2):
        try:
            v = float(r["critical_px"]) if r.get("critical_px") not in (None, "") else math.sqrt(
                float(r["w"]) * float(r["h"]))
        except (TypeError, ValueError):
            raise CnnError(f"sizes file {path} line {i}: not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise CnnError(f"sizes file {path} line {i}: the critical dimension must be > 0, got {v}")
        out[Path(r["path"]).as_posix()] = v
    return out


# ---- degradation -----------------------------------------------------------------------
def n_cap(shape: Sequence[int], critical_px: float, input_hw: Sequence[int]) -> float:
    """The cycles the model sees at its own resolution: d_c in model-input pixels / 2 (at most the image's)."""
    h, w = shape[:2]
    sy, sx = min(1.0, input_hw[0] / h), min(1.0, input_hw[1] / w)
    return critical_px * math.sqrt(sx * sy) / 2.0


def degrade(image: np.ndarray, critical_px: float, n: float, input_hw: Sequence[int]) -> tuple[np.ndarray, float]:
    """``image`` with its target across ``n`` cycles, at the model's input size; and the N it really has.

    Area-downsample so d_c covers 2n pixels, then resample to the input (bilinear when enlarging,
    area when shrinking). At or above :func:`n_cap` the image is resized straight to the input.
    """
    import cv2

    H, W = image.shape[:2]
    ih, iw = int(input_hw[0]), int(input_hw[1])
    cap = n_cap(image.shape, critical_px, input_hw)
    if n >= cap:
        out = image if (ih, iw) == (H, W) else cv2.resize(image, (iw, ih), interpolation=cv2.INTER_AREA)
        return out, cap
    s = 2.0 * n / critical_px
    w2, h2 = max(1, round(W * s)), max(1, round(H * s))
    small = cv2.resize(image, (w2, h2), interpolation=cv2.INTER_AREA)
    interp = cv2.INTER_AREA if (w2 >= iw and h2 >= ih) else cv2.INTER_LINEAR
    out = cv2.resize(small, (iw, ih), interpolation=interp)
    n_eff = critical_px * math.sqrt(min(w2 / W, iw / W) * min(h2 / H, ih / H)) / 2.0
    return out, min(n_eff, cap)


def n_grid(n_min: float, n_max: float, points: int) -> np.ndarray:
    if not (math.isfinite(n_min) and n_min > 0):
        raise CnnError(f"--n-min must be a positive number of cycles, got {n_min}")
    if not (math.isfinite(n_max) and n_max > n_min):
        raise CnnError(f"--n-max ({n_max}) must be above --n-min ({n_min})")
    if not MIN_POINTS <= points <= MAX_POINTS:
        raise CnnError(f"--n-points must be in [{MIN_POINTS}, {MAX_POINTS}], got {points}")
    return np.geomspace(n_min, n_max, points)


# ---- the fit ---------------------------------------------------------------------------
def ttpf(n, n50: float) -> np.ndarray:
    """Eq 4.8 (rpa_sensor_quality's, the one home of it)."""
    from rpa_sensor_quality.criteria import johnson_probability

    return johnson_probability(n, n50)


def model_p(n, n50: float, chance: float) -> np.ndarray:
    return chance + (1.0 - chance) * ttpf(n, n50)


def _loglik_table(n: np.ndarray, y: np.ndarray, chance: float, cands: np.ndarray) -> np.ndarray:
    """[images, candidates] log-likelihood of each image's trials under each candidate N50."""
    eps = 1e-12
    out = np.empty((n.shape[0], cands.size))
    for m, c in enumerate(cands):
        p = np.clip(model_p(n, c, chance), eps, 1 - eps)
        out[:, m] = np.where(y, np.log(p), np.log1p(-p)).sum(1)
    return out


def _nll(n: np.ndarray, y: np.ndarray, chance: float, n50: float) -> float:
    p = np.clip(model_p(n, n50, chance), 1e-12, 1 - 1e-12)
    return -float(np.where(y, np.log(p), np.log1p(-p)).sum())


def _candidates(n: np.ndarray) -> np.ndarray:
    lo, hi = float(np.min(n)), float(np.max(n))
    return np.geomspace(lo / 10.0, hi * 10.0, N50_SCAN)


def _refine(n, y, chance, cands: np.ndarray, m: int) -> float:
    """Golden-section search on log N50 between the scan's neighbours of its best candidate ``m``."""
    a = math.log(cands[max(m - 1, 0)])
    b = math.log(cands[min(m + 1, cands.size - 1)])
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = _nll(n, y, chance, math.exp(c)), _nll(n, y, chance, math.exp(d))
    for _ in range(60):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = _nll(n, y, chance, math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = _nll(n, y, chance, math.exp(d))
        if b - a < 1e-9:
            break
    return math.exp(0.5 * (a + b))


def wilson(k, n, z: float = 1.959963984540054) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval for k successes in n trials (95 % by default)."""
    k, n = np.asarray(k, float), np.asarray(n, float)
    p = np.where(n > 0, k / np.maximum(n, 1), 0.0)
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return np.clip(centre - half, 0, 1), np.clip(centre + half, 0, 1)


def chi2_sf(x: float, df: int) -> float:
    """P(chi-square_df > x): the regularised upper incomplete gamma Q(df/2, x/2) (series / continued fraction)."""
    if df < 1:
        return float("nan")
    if x <= 0:
        return 1.0
    a, t = df / 2.0, x / 2.0
    gln = math.lgamma(a)
    if t < a + 1:  # series for P, Q = 1 - P
        ap, s, d = a, 1.0 / a, 1.0 / a
        for _ in range(1000):
            ap += 1
            d *= t / ap
            s += d
            if abs(d) < abs(s) * 1e-15:
                break
        return max(0.0, 1.0 - s * math.exp(-t + a * math.log(t) - gln))
    b, c, d = t + 1 - a, 1e300, 1.0 / (t + 1 - a)  # Lentz's continued fraction for Q
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = 1e-300 if abs(d) < 1e-300 else d
        c = b + an / c
        c = 1e-300 if abs(c) < 1e-300 else c
        d = 1.0 / d
        h *= d * c
        if abs(d * c - 1) < 1e-15:
            break
    return math.exp(-t + a * math.log(t) - gln) * h


@dataclass
class TaskFit:
    task: Task
    n_grid: np.ndarray  # (J,)
    n: np.ndarray  # (I, J) cycles each image actually had
    correct: np.ndarray  # (I, J) bool
    n50: float = math.nan
    ci: tuple[float, float] = (math.nan, math.nan)
    deviance: float = math.nan
    df: int = 0
    p_value: float = math.nan
    bracketed: bool = True
    boot: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def points(self) -> list[dict]:
        k = self.correct.sum(0)
        m = self.correct.shape[0]
        lo, hi = wilson(k, np.full_like(k, m))
        pred = model_p(self.n, self.n50, self.task.chance).mean(0) if math.isfinite(self.n50) else [math.nan] * k.size
        return [{"n_grid": float(g), "n_mean": float(self.n[:, j].mean()), "trials": int(m), "correct": int(k[j]),
                 "p": float(k[j] / m), "ci95_wilson": [float(lo[j]), float(hi[j])], "p_fit": float(pred[j])}
                for j, g in enumerate(self.n_grid)]


def fit(tf: TaskFit, bootstrap: int = 200, seed: int = 0) -> TaskFit:
    """Maximum-likelihood N50, percentile-bootstrap interval (images resampled) and the deviance test."""
    n, y, c = tf.n, tf.correct, tf.task.chance
    cands = _candidates(n)
    table = _loglik_table(n, y, c, cands)
    m = int(np.argmax(table.sum(0)))
    tf.n50 = _refine(n, y, c, cands, m)
    tf.bracketed = 0 < m < cands.size - 1 and float(n.min()) <= tf.n50 <= float(n.max())
    rng = np.random.default_rng(seed)
    n_img = n.shape[0]
    if bootstrap:
        w = rng.multinomial(n_img, np.full(n_img, 1.0 / n_img), size=bootstrap).astype(float)  # (B, I) image weights
        ll = w @ table  # (B, candidates)
        best = np.argmax(ll, 1)
        # parabolic refinement on log N50 between neighbours
        logc = np.log(cands)
        j = np.clip(best, 1, cands.size - 2)
        y0, y1, y2 = ll[np.arange(bootstrap), j - 1], ll[np.arange(bootstrap), j], ll[np.arange(bootstrap), j + 1]
        den = y0 - 2 * y1 + y2
        off = np.where(np.abs(den) > 1e-12, 0.5 * (y0 - y2) / np.where(den == 0, 1, den), 0.0)
        est = np.exp(logc[j] + np.clip(off, -1, 1) * (logc[1] - logc[0]))
        tf.boot = est
        tf.ci = (float(np.percentile(est, 2.5)), float(np.percentile(est, 97.5)))
    k = y.sum(0).astype(float)
    tot = np.full_like(k, n_img)
    e = model_p(n, tf.n50, c).sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(k > 0, k * np.log(k / e), 0.0)
        t2 = np.where(tot - k > 0, (tot - k) * np.log((tot - k) / np.maximum(tot - e, 1e-12)), 0.0)
    tf.deviance = float(2 * np.sum(t1 + t2))
    tf.df = int(k.size - 1)
    tf.p_value = chi2_sf(tf.deviance, tf.df)
    return tf


# ---- measuring -------------------------------------------------------------------------
def read_image(path: str, channels: int) -> np.ndarray:
    import cv2

    buf = np.fromfile(path, np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR) if buf.size else None
    if img is None:
        raise CnnError(f"image {path}: cannot decode it")
    return img


def measure(clf, items: Sequence[Item], tasks: Sequence[Task], grid: np.ndarray, progress: bool = True,
            on_image: Callable[[int], None] | None = None, seed: int = 0) -> list[TaskFit]:
    """P(correct) at each N of ``grid`` for each task: one forward pass per image (all N in one batch).

    Each task keeps the same number of images per alternative (a seeded subsample of the larger
    ones), so the forced-choice floor 1/m holds whatever the model's bias.
    """
    idx = {c: i for i, c in enumerate(clf.classes)}
    per_task: list[tuple[list, list, list]] = [([], [], []) for _ in tasks]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(items), desc="n50", unit="img", leave=False)
    for k, it in enumerate(items):
        img = read_image(it.path, clf.channels)
        outs = [degrade(img, it.critical_px, float(n), clf.input_size) for n in grid]
        batch = np.stack([clf.preprocess(o) for o, _ in outs])
        probs = clf.probabilities(batch)  # (J, classes)
        ns = np.array([ne for _, ne in outs])
        for t, task in enumerate(tasks):
            if it.label not in task.classes:
                continue
            cls = [idx[c] for c in task.classes]
            group = [a for a, alt in enumerate(task.alternatives) for _ in alt]
            pred = np.asarray(group)[np.argmax(probs[:, cls], 1)]
            truth = next(a for a, alt in enumerate(task.alternatives) if it.label in alt)
            per_task[t][0].append(ns)
            per_task[t][1].append(pred == truth)
            per_task[t][2].append(truth)
        if bar is not None:
            bar.update()
        if on_image is not None:
            on_image(k)
    if bar is not None:
        bar.close()
    out = []
    rng = np.random.default_rng(seed)
    for task, (ns, ys, truths) in zip(tasks, per_task, strict=True):
        alts = np.asarray(truths, int)
        counts = np.bincount(alts, minlength=len(task.alternatives))
        if counts.min() == 0:
            empty = [task.alternatives[a] for a in np.flatnonzero(counts == 0)]
            raise CnnError(f"task {task.name}: no image of the set belongs to alternative(s) "
                           + ", ".join("+".join(a) for a in empty))
        # the same number of images per alternative: then a guess, however biased, is right 1/m of the time
        keep = np.sort(np.concatenate([rng.choice(np.flatnonzero(alts == a), counts.min(), replace=False)
                                       for a in range(len(task.alternatives))]))
        out.append(TaskFit(task, np.asarray(grid, float), np.asarray(ns)[keep], np.asarray(ys, bool)[keep]))
    return out


def check_model_set(classes: Sequence[str], items: Sequence[Item], meta_path: str) -> None:
    """Every label of the set must be one of the model's classes (its metadata)."""
    unknown = sorted({it.label for it in items} - set(classes))
    if unknown:
        raise CnnError(f"model/metadata mismatch: the set's class(es) {', '.join(unknown)} are not among the "
                       f"model's classes ({', '.join(classes)}) in {meta_path}")


def input_caps(items: Sequence[Item], input_hw: Sequence[int], channels: int) -> list[float]:
    """Per image, the N at which the model sees it at its full input resolution (:func:`n_cap`)."""
    return [n_cap(read_image(it.path, channels).shape, it.critical_px, input_hw) for it in items]


def check_grid_reaches(grid: np.ndarray, items: Sequence[Item], caps: Sequence[float], input_hw: Sequence[int]) -> None:
    """The grid must reach the N at which every image is seen at the model's full input resolution."""
    need = max(caps)
    if float(grid[-1]) < need * (1 - 1e-9):
        worst = items[int(np.argmax(caps))]
        raise CnnError(f"the N grid (max {grid[-1]:.4g} cycles) never reaches the model's input resolution "
                       f"({input_hw[0]}x{input_hw[1]}): {Path(worst.path).name} is seen at full resolution only at "
                       f"N = {need:.4g}; raise --n-max to at least that (or leave it out)")


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def human_n50(task: str) -> float | None:
    from rpa_sensor_quality.criteria import CRITERIA

    return CRITERIA[HUMAN_CRITERIA].thresholds.get(task)


def criteria_document(name: str, fits: Sequence[TaskFit], provenance: dict) -> dict:
    """What sensor_quality's criteria loader reads (``name``, ``kind``, ``thresholds``, ``provenance``)."""
    return {"name": f"cnn:{name}", "kind": "johnson",
            "description": f"N50 in cycles measured for CNN {name} by rpa_cnn n50 (chance-corrected TTPF, Eq 4.8)",
            "thresholds": {f.task.name: float(f.n50) for f in fits},
            "provenance": {**provenance, "fit": {f.task.name: {
                "ci95_bootstrap": [round(f.ci[0], 6), round(f.ci[1], 6)], "chance": f.task.chance,
                "alternatives": f.task.describe(), "deviance": round(f.deviance, 4), "df": f.df,
                "p_value": round(f.p_value, 6), "bracketed": f.bracketed} for f in fits},
                "forced_choice": FORCED_CHOICE_NOTE, "assumptions": ASSUMPTIONS}}


def report_document(name: str, fits: Sequence[TaskFit], provenance: dict, bootstrap: int) -> dict:
    return {"criteria": f"cnn:{name}", "provenance": provenance, "forced_choice_correction": FORCED_CHOICE_NOTE,
            "assumptions": ASSUMPTIONS, "model_curve": "P = P_chance + (1 - P_chance) (N/N50)^E / (1 + (N/N50)^E), "
            "E = 2.7 + 0.7 N/N50 (thesis Eq 4.8)", "fit": "maximum likelihood, binomial per trial",
            "interval": f"95 % percentile bootstrap over images ({bootstrap} resamples)",
            "goodness_of_fit": "deviance over grid points vs chi-square, df = points - 1",
            "tasks": [{"task": f.task.name, "alternatives": f.task.describe(), "chance": f.task.chance,
                       "n50": f.n50, "ci95": list(f.ci), "bracketed": f.bracketed, "deviance": f.deviance,
                       "df": f.df, "p_value": f.p_value, "human_n50": human_n50(f.task.name),
                       "images": int(f.correct.shape[0]), "points": f.points()} for f in fits]}


def plot_fits(fits: Sequence[TaskFit], path: str | os.PathLike, title: str) -> Path:
    """Measured P vs N with Wilson 95 % intervals, the fitted curve, the chance floor and the human curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(fits), figsize=(5.4 * len(fits), 4.2), squeeze=False, constrained_layout=True)
    for ax, f in zip(axes[0], fits, strict=True):
        pts = f.points()
        x = np.array([p["n_mean"] for p in pts])
        p = np.array([p["p"] for p in pts])
        lo = np.array([q["ci95_wilson"][0] for q in pts])
        hi = np.array([q["ci95_wilson"][1] for q in pts])
        ax.errorbar(x, p, yerr=[np.clip(p - lo, 0, None), np.clip(hi - p, 0, None)], fmt="o", color="k",
                    capsize=3, ms=4,
                    label=f"measured ({f.correct.shape[0]} images, Wilson 95 %)")
        xs = np.geomspace(min(x.min(), f.n_grid.min()) * 0.8, max(x.max(), f.n_grid.max()) * 1.2, 300)
        c = f.task.chance
        ax.plot(xs, model_p(xs, f.n50, c), "C0-", lw=2,
                label=f"CNN fit N50 {f.n50:.3g} [{f.ci[0]:.3g}, {f.ci[1]:.3g}]")
        h = human_n50(f.task.name)
        if h is not None:
            ax.plot(xs, model_p(xs, h, c), "C1--", lw=1.5, label=f"human ({HUMAN_CRITERIA}) N50 {h:g}")
        ax.axhline(c, color="grey", ls=":", lw=1, label=f"chance {c:.3g}")
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("cycles across the target N")
        ax.set_ylabel("P(correct)")
        ax.set_title(f"{f.task.name}: {f.task.describe()}\ndeviance {f.deviance:.3g}, df {f.df}, "
                     f"p {f.p_value:.3g}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def default_provenance(model_path: Path, meta: dict, data: Path, items: Sequence[Item], grid: np.ndarray,
                       seed: int) -> dict:
    return {"model": str(model_path.resolve()), "model_sha256": file_sha256(model_path),
            "model_created": meta.get("created"), "classes": list(meta["classes"]),
            "input_size": list(meta["input_size"]), "data": str(data.resolve()), "images": len(items),
            "n_grid": [round(float(g), 6) for g in grid], "seed": seed,
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
