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
3. **Fit**: P(N) = P_chance + (1 - P_chance - lapse) TTPF(N; N50_ttpf), TTPF = Eq 4.8,
   P_chance = 1/m for m alternatives (forced choice: a guess is right 1/m of the time), lapse =
   the model's own error at full resolution (a CNN that is 97.5 % right on sharp images tops out
   at 0.975, not 1; without the term the fit pushes N50 up to reach 1). N50_ttpf and the lapse by
   joint maximum likelihood (binomial per trial, a log-spaced scan of N50 x lapse, then
   golden-section refinement); ``lapse`` may instead be given. Grid points whose inputs are those
   of an earlier point for every image (two N that floor to the same pixels) are dropped. The
   N50 served is the fitted curve's 50 %-above-chance point (P = P_chance + (1 - P_chance) / 2,
   the chance-corrected 50 % of the human N50), which is N50_ttpf when the lapse is 0. The
   interval is a percentile bootstrap over images; goodness of fit is the deviance over the grid
   points against chi-square with (points - fitted parameters) degrees of freedom, and a fit it
   rejects (p < 0.01 by default) is not served.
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
N50_SCAN = 240  # log-spaced N50 candidates in the scan (bootstrap resolution before refinement)
LAPSE_MAX, LAPSE_STEPS = 0.2, 41  # the lapse scan: 0 .. 0.2 (at most half the range above chance), 0.005 steps
MIN_FIT_P = 0.01  # a fit whose deviance gives p below this is not served
_TASK_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
FORCED_CHOICE_NOTE = ("forced choice: P = P_chance + (1 - P_chance - lapse) * TTPF(N; N50_ttpf), P_chance = 1 / "
                      "alternatives (each task uses the same number of images per alternative, so any guess is "
                      "right 1/m of the time), lapse = the model's own error rate at full resolution; the N50 "
                      "reported and served is where the fitted P is halfway from chance to 1 (chance-corrected "
                      "P = 0.5), as for the human N50; without a lapse it is N50_ttpf")
MODEL_CURVE = ("P = P_chance + (1 - P_chance - lapse) (N/N50_ttpf)^E / (1 + (N/N50_ttpf)^E), E = 2.7 + 0.7 "
               "N/N50_ttpf (thesis Eq 4.8 between the guess rate and the model's ceiling 1 - lapse)")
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


def model_p(n, n50: float, chance: float, lapse: float = 0.0) -> np.ndarray:
    """P(correct) = chance + (1 - chance - lapse) TTPF(N; N50): the floor is the guess rate, the ceiling the
    model's own accuracy at full resolution (1 - lapse)."""
    return chance + (1.0 - chance - lapse) * ttpf(n, n50)


def max_lapse(chance: float) -> float:
    """The largest lapse the fit considers: LAPSE_MAX, and at most half the range above chance."""
    return min(LAPSE_MAX, (1.0 - chance) / 2.0)


def crossing(n50, chance: float, lapse) -> np.ndarray:
    """The N at which ``model_p`` is halfway from chance to 1 (P = chance + (1 - chance) / 2, the
    "50 % above chance" point); the N50 itself when there is no lapse. Bisection on log N."""
    n50, lapse = np.asarray(n50, float), np.asarray(lapse, float)
    target = 0.5 * (1.0 - chance) / (1.0 - chance - lapse)  # the TTPF value there
    lo, hi = np.log(n50) - math.log(100.0), np.log(n50) + math.log(100.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        below = ttpf(np.exp(mid) / n50, 1.0) < target  # Eq 4.8 depends on N / N50 only
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return np.exp(0.5 * (lo + hi))


def measured_crossing(n_mean: Sequence[float], p: Sequence[float], chance: float) -> float | None:
    """Where a measured curve first reaches chance + (1 - chance) / 2, interpolated on log N between the
    points either side; None when it never does (or starts above it)."""
    level = chance + 0.5 * (1.0 - chance)
    x, y = np.asarray(n_mean, float), np.asarray(p, float)
    order = np.argsort(x)
    x, y = x[order], y[order]
    for j in range(1, x.size):
        if y[j - 1] < level <= y[j]:
            t = (level - y[j - 1]) / (y[j] - y[j - 1])
            return float(math.exp(math.log(x[j - 1]) + t * (math.log(x[j]) - math.log(x[j - 1]))))
    return None


def _lapses(chance: float, lapse: float | None) -> np.ndarray:
    if lapse is not None:
        return np.array([float(lapse)])
    return np.linspace(0.0, max_lapse(chance), LAPSE_STEPS)


def _loglik_table(n: np.ndarray, y: np.ndarray, chance: float, cands: np.ndarray, lapses: np.ndarray) -> np.ndarray:
    """[images, candidates x lapses] log-likelihood of each image's trials under each (N50, lapse)."""
    eps = 1e-12
    out = np.empty((n.shape[0], cands.size, lapses.size))
    yy = y[..., None]
    for m, c in enumerate(cands):
        t = ttpf(n, c)[..., None]
        p = np.clip(chance + (1.0 - chance - lapses) * t, eps, 1 - eps)
        out[:, m, :] = np.where(yy, np.log(p), np.log1p(-p)).sum(1)
    return out.reshape(n.shape[0], -1)


def _nll(n: np.ndarray, y: np.ndarray, chance: float, n50: float, lapse: float = 0.0) -> float:
    p = np.clip(model_p(n, n50, chance, lapse), 1e-12, 1 - 1e-12)
    return -float(np.where(y, np.log(p), np.log1p(-p)).sum())


def _candidates(n: np.ndarray) -> np.ndarray:
    lo, hi = float(np.min(n)), float(np.max(n))
    return np.geomspace(lo / 10.0, hi * 10.0, N50_SCAN)


def _golden(f: Callable[[float], float], a: float, b: float) -> float:
    """The minimum of a unimodal ``f`` on [a, b] by golden-section search."""
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(80):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
        if b - a < 1e-10:
            break
    return 0.5 * (a + b)


def _refine(n, y, chance, cands: np.ndarray, m: int, lapses: np.ndarray, k: int) -> tuple[float, float]:
    """(N50, lapse) of least NLL near the scan's best cell (m, k): golden-section searches on log N50
    and on the lapse in turn (coordinate descent), each within two scan steps of the current point."""
    log_n50, lapse = math.log(cands[m]), float(lapses[k])
    lo_n, hi_n = math.log(cands[0]), math.log(cands[-1])
    dn = math.log(cands[1] / cands[0])
    dl = float(lapses[1] - lapses[0]) if lapses.size > 1 else 0.0
    for _ in range(8 if lapses.size > 1 else 1):
        log_n50 = _golden(lambda v, lam=lapse: _nll(n, y, chance, math.exp(v), lam),
                          max(lo_n, log_n50 - 2 * dn), min(hi_n, log_n50 + 2 * dn))
        if lapses.size > 1:
            lapse = _golden(lambda v, ln=log_n50: _nll(n, y, chance, math.exp(ln), v),
                            max(0.0, lapse - 2 * dl), min(float(lapses[-1]), lapse + 2 * dl))
    return math.exp(log_n50), lapse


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
    n50: float = math.nan  # served: the fitted curve's 50 %-above-chance point (chance-corrected P = 0.5)
    ci: tuple[float, float] = (math.nan, math.nan)
    n50_ttpf: float = math.nan  # Eq 4.8's N50 parameter of the fitted curve (= n50 when the lapse is 0)
    ci_ttpf: tuple[float, float] = (math.nan, math.nan)
    lapse: float = 0.0  # the model's error at full resolution: P tops out at 1 - lapse
    lapse_fitted: bool = True  # False: the lapse was given (--lapse VALUE), not fitted
    lapse_ci: tuple[float, float] = (math.nan, math.nan)
    deviance: float = math.nan
    df: int = 0
    p_value: float = math.nan
    bracketed: bool = True
    rejected: bool = False  # the deviance rejects the fit (p below the CLI's --min-fit-p): not served
    dropped_points: list[float] = field(default_factory=list)  # grid N that duplicated another after flooring
    boot: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def params(self) -> int:
        return 2 if self.lapse_fitted else 1

    def points(self) -> list[dict]:
        k = self.correct.sum(0)
        m = self.correct.shape[0]
        lo, hi = wilson(k, np.full_like(k, m))
        pred = (model_p(self.n, self.n50_ttpf, self.task.chance, self.lapse).mean(0) if math.isfinite(self.n50)
                else [math.nan] * k.size)
        return [{"n_grid": float(g), "n_mean": float(self.n[:, j].mean()), "trials": int(m), "correct": int(k[j]),
                 "p": float(k[j] / m), "ci95_wilson": [float(lo[j]), float(hi[j])], "p_fit": float(pred[j])}
                for j, g in enumerate(self.n_grid)]

    def measured_crossing(self) -> float | None:
        pts = self.points()
        return measured_crossing([p["n_mean"] for p in pts], [p["p"] for p in pts], self.task.chance)


def dedupe_points(tf: TaskFit) -> TaskFit:
    """Drop grid points whose degraded images are those of an earlier point for every image (two N that
    floor to the same pixel count, or both at or above the model's resolution): the same trials counted
    twice would inflate the degrees of freedom."""
    keep: list[int] = []
    for j in range(tf.n.shape[1]):
        if any(np.array_equal(tf.n[:, j], tf.n[:, k]) for k in keep):
            tf.dropped_points.append(float(tf.n_grid[j]))
        else:
            keep.append(j)
    tf.n_grid, tf.n, tf.correct = tf.n_grid[keep], tf.n[:, keep], tf.correct[:, keep]
    return tf


def fit(tf: TaskFit, bootstrap: int = 200, seed: int = 0, lapse: float | None = None) -> TaskFit:
    """Maximum-likelihood N50 and lapse (jointly; the guess rate is fixed at chance), percentile-bootstrap
    intervals (images resampled) and the deviance test. ``lapse``: a given lapse instead of a fitted one."""
    n, y, c = tf.n, tf.correct, tf.task.chance
    if lapse is not None and not 0.0 <= lapse < 1.0 - c:
        raise CnnError(f"--lapse must be in [0, {1 - c:.3g}) for task {tf.task.name} (chance {c:.3g}), got {lapse}")
    lapses = _lapses(c, lapse)
    tf.lapse_fitted = lapse is None
    cands = _candidates(n)
    table = _loglik_table(n, y, c, cands, lapses)
    m, k = divmod(int(np.argmax(table.sum(0))), lapses.size)
    tf.n50_ttpf, tf.lapse = _refine(n, y, c, cands, m, lapses, k)
    tf.n50 = float(crossing(tf.n50_ttpf, c, tf.lapse))
    tf.bracketed = 0 < m < cands.size - 1 and float(n.min()) <= tf.n50 <= float(n.max())
    rng = np.random.default_rng(seed)
    n_img = n.shape[0]
    if bootstrap:
        w = rng.multinomial(n_img, np.full(n_img, 1.0 / n_img), size=bootstrap).astype(float)  # (B, I) image weights
        ll = (w @ table).reshape(bootstrap, cands.size, lapses.size)  # (B, candidates, lapses)
        flat = np.argmax(ll.reshape(bootstrap, -1), 1)
        best, kb = flat // lapses.size, flat % lapses.size
        prof = ll[np.arange(bootstrap), :, kb]  # (B, candidates) at each resample's best lapse
        # parabolic refinement on log N50 between neighbours
        logc = np.log(cands)
        j = np.clip(best, 1, cands.size - 2)
        rows = np.arange(bootstrap)
        y0, y1, y2 = prof[rows, j - 1], prof[rows, j], prof[rows, j + 1]
        den = y0 - 2 * y1 + y2
        off = np.where(np.abs(den) > 1e-12, 0.5 * (y0 - y2) / np.where(den == 0, 1, den), 0.0)
        est = np.exp(logc[j] + np.clip(off, -1, 1) * (logc[1] - logc[0]))
        lb = lapses[kb]
        tf.boot = crossing(est, c, lb)
        tf.ci = (float(np.percentile(tf.boot, 2.5)), float(np.percentile(tf.boot, 97.5)))
        tf.ci_ttpf = (float(np.percentile(est, 2.5)), float(np.percentile(est, 97.5)))
        tf.lapse_ci = (float(np.percentile(lb, 2.5)), float(np.percentile(lb, 97.5)))
    kk = y.sum(0).astype(float)
    tot = np.full_like(kk, n_img)
    e = model_p(n, tf.n50_ttpf, c, tf.lapse).sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(kk > 0, kk * np.log(kk / e), 0.0)
        t2 = np.where(tot - kk > 0, (tot - kk) * np.log((tot - kk) / np.maximum(tot - e, 1e-12)), 0.0)
    tf.deviance = float(2 * np.sum(t1 + t2))
    tf.df = int(kk.size - tf.params)
    tf.p_value = chi2_sf(tf.deviance, tf.df)
    return tf


def judge(fits: Sequence[TaskFit], min_p: float) -> list[TaskFit]:
    """Mark the fits whose deviance rejects them (p < ``min_p``; a fit without degrees of freedom cannot be
    judged and is kept); return the rejected ones."""
    for f in fits:
        f.rejected = bool(math.isfinite(f.p_value) and f.p_value < min_p)
    return [f for f in fits if f.rejected]


# ---- measuring -------------------------------------------------------------------------
def read_image(path: str, channels: int) -> np.ndarray:
    import cv2

    buf = np.fromfile(path, np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR) if buf.size else None
    if img is None:
        raise CnnError(f"image {path}: cannot decode it")
    return img


def measure(clf, items: Sequence[Item], tasks: Sequence[Task], grid: np.ndarray, progress: bool = True,
            on_image: Callable[[int], None] | None = None, seed: int = 0,
            skipped: list[Item] | None = None) -> list[TaskFit]:
    """P(correct) at each N of ``grid`` for each task: one forward pass per image (all N in one batch).

    Each task keeps the same number of images per alternative (a seeded subsample of the larger
    ones), so the forced-choice floor 1/m holds whatever the model's bias. An image that cannot be
    decoded is left out and appended to ``skipped``; grid points that give every image the same
    input as an earlier point are dropped (:func:`dedupe_points`).
    """
    idx = {c: i for i, c in enumerate(clf.classes)}
    per_task: list[tuple[list, list, list]] = [([], [], []) for _ in tasks]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(items), desc="n50", unit="img", leave=False)
    for k, it in enumerate(items):
        try:
            img = read_image(it.path, clf.channels)
        except CnnError:
            if skipped is not None:
                skipped.append(it)
            img = None
        if img is not None:
            _score(clf, idx, img, it, tasks, grid, per_task)
        if bar is not None:
            bar.update()
        if on_image is not None:
            on_image(k)
    if bar is not None:
        bar.close()
    rng = np.random.default_rng(seed)
    return [_balanced(task, ns, ys, truths, grid, rng) for task, (ns, ys, truths) in zip(tasks, per_task, strict=True)]


def _score(clf, idx: dict[str, int], img: np.ndarray, it: Item, tasks: Sequence[Task], grid: np.ndarray,
           per_task: list[tuple[list, list, list]]) -> None:
    """One image at every N of the grid in one batch: per task its N, whether it was right, its alternative."""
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


def _balanced(task: Task, ns: list, ys: list, truths: list, grid: np.ndarray, rng: np.random.Generator) -> TaskFit:
    """The task's trials with the same number of images per alternative: then a guess, however biased,
    is right 1/m of the time."""
    alts = np.asarray(truths, int)
    counts = np.bincount(alts, minlength=len(task.alternatives))
    if not truths or counts.min() == 0:
        empty = [task.alternatives[a] for a in np.flatnonzero(counts == 0)]
        raise CnnError(f"task {task.name}: no image of the set belongs to alternative(s) "
                       + ", ".join("+".join(a) for a in empty))
    keep = np.sort(np.concatenate([rng.choice(np.flatnonzero(alts == a), counts.min(), replace=False)
                                   for a in range(len(task.alternatives))]))
    return dedupe_points(TaskFit(task, np.asarray(grid, float), np.asarray(ns)[keep], np.asarray(ys, bool)[keep]))


def check_model_set(classes: Sequence[str], items: Sequence[Item], meta_path: str) -> None:
    """Every label of the set must be one of the model's classes (its metadata)."""
    unknown = sorted({it.label for it in items} - set(classes))
    if unknown:
        raise CnnError(f"model/metadata mismatch: the set's class(es) {', '.join(unknown)} are not among the "
                       f"model's classes ({', '.join(classes)}) in {meta_path}")


def input_caps(items: Sequence[Item], input_hw: Sequence[int], channels: int,
               skipped: list[Item] | None = None) -> tuple[list[Item], list[float]]:
    """(the images that decode, per image the N at which the model sees it at its full input resolution,
    :func:`n_cap`); an image that does not decode is appended to ``skipped`` (or raises without it)."""
    ok, caps = [], []
    for it in items:
        try:
            img = read_image(it.path, channels)
        except CnnError:
            if skipped is None:
                raise
            skipped.append(it)
            continue
        ok.append(it)
        caps.append(n_cap(img.shape, it.critical_px, input_hw))
    if not ok:
        raise CnnError(f"labelled set: none of its {len(items)} image(s) can be decoded, e.g. {items[0].path}")
    return ok, caps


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


def _fit_summary(f: TaskFit) -> dict:
    """One task's fit as the criteria file's provenance and the report record it (full precision)."""
    mc = f.measured_crossing()
    return {"n50": f.n50, "ci95_bootstrap": list(f.ci), "n50_ttpf": f.n50_ttpf, "ci95_ttpf": list(f.ci_ttpf),
            "lapse": f.lapse, "lapse_fitted": f.lapse_fitted, "ci95_lapse": list(f.lapse_ci),
            "chance": f.task.chance, "alternatives": f.task.describe(), "deviance": f.deviance, "df": f.df,
            "p_value": f.p_value, "rejected": f.rejected, "served": not f.rejected, "bracketed": f.bracketed,
            "measured_crossing": mc, "dropped_grid_points": list(f.dropped_points)}


def _finite(d):
    """``d`` with NaN floats as None (YAML and strict JSON)."""
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_finite(v) for v in d]
    if isinstance(d, float) and not math.isfinite(d):
        return None
    return d


def criteria_document(name: str, fits: Sequence[TaskFit], provenance: dict) -> dict:
    """What sensor_quality's criteria loader reads (``name``, ``kind``, ``thresholds``, ``provenance``).
    A task whose fit the deviance rejects (``rejected``) is not served: it is only in the provenance."""
    return {"name": f"cnn:{name}", "kind": "johnson",
            "description": f"N50 in cycles measured for CNN {name} by rpa_cnn n50 (the fitted curve's 50 % above "
                           "chance point; Eq 4.8 with a chance floor and a lapse ceiling)",
            "thresholds": {f.task.name: float(f.n50) for f in fits if not f.rejected},
            "provenance": {**provenance, "fit": {f.task.name: _finite(_fit_summary(f)) for f in fits},
                           "forced_choice": FORCED_CHOICE_NOTE, "assumptions": ASSUMPTIONS}}


def report_document(name: str, fits: Sequence[TaskFit], provenance: dict, bootstrap: int,
                    min_p: float = MIN_FIT_P) -> dict:
    return _finite({
        "criteria": f"cnn:{name}", "provenance": provenance, "forced_choice_correction": FORCED_CHOICE_NOTE,
        "assumptions": ASSUMPTIONS, "model_curve": MODEL_CURVE,
        "fit": "maximum likelihood, binomial per trial, N50 and lapse jointly (guess rate fixed at chance)",
        "interval": f"95 % percentile bootstrap over images ({bootstrap} resamples)",
        "goodness_of_fit": f"deviance over grid points vs chi-square, df = points - fitted parameters; a fit with "
                           f"p < {min_p:g} is rejected and not served",
        "tasks": [{"task": f.task.name, **_fit_summary(f), "ci95": list(f.ci), "human_n50": human_n50(f.task.name),
                   "images": int(f.correct.shape[0]), "points": f.points()} for f in fits]})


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
        ax.plot(xs, model_p(xs, f.n50_ttpf, c, f.lapse), "C0-", lw=2,
                label=f"CNN fit N50 {f.n50:.3g} [{f.ci[0]:.3g}, {f.ci[1]:.3g}], lapse {f.lapse:.3f}")
        h = human_n50(f.task.name)
        if h is not None:
            ax.plot(xs, model_p(xs, h, c), "C1--", lw=1.5, label=f"human ({HUMAN_CRITERIA}) N50 {h:g}")
        ax.axhline(c, color="grey", ls=":", lw=1, label=f"chance {c:.3g}")
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("cycles across the target N")
        ax.set_ylabel("P(correct)")
        ax.set_title(f"{f.task.name}: {f.task.describe()}\ndeviance {f.deviance:.3g}, df {f.df}, "
                     f"p {f.p_value:.3g}" + (" REJECTED, not served" if f.rejected else ""), fontsize=9)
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
