"""The sweep's statistics: the spread of repeats, the effect rule (a paired t-test on same-seed
differences) and the mean curves (pure, unit-tested with hand-made numbers and closed forms)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rpa_cnn.errors import CnnError
from rpa_cnn.sweep.config import change_text

if TYPE_CHECKING:
    from rpa_cnn.sweep.config import SweepConfig, Variant
    from rpa_cnn.sweep.run import RunRecord

EFFECTS = ("positive", "negative", "within noise", "not enough repeats")


def spread(values: Sequence[float], mode: str = "std") -> float:
    """The +- figure of a set of repeats: sample std (ddof=1) or half the min-max range; 0 for one value."""
    v = [float(x) for x in values if not math.isnan(float(x))]
    if len(v) < 2:
        return 0.0
    if mode == "std":
        return statistics.stdev(v)
    if mode == "minmax":
        return (max(v) - min(v)) / 2.0
    raise CnnError(f"spread must be 'std' or 'minmax' (got {mode!r})")


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        even = m * (b - m) * x / ((a + m2 - 1) * (a + m2))
        odd = -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1))
        for num in (even, odd):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, df: int) -> float:
    """P(|T| >= |t|) for Student's t with ``df`` degrees of freedom."""
    if math.isinf(t):
        return 0.0
    return betainc(df / 2.0, 0.5, df / (df + t * t))


def t_quantile(q: float, df: int) -> float:
    """The ``q`` quantile (q > 0.5) of Student's t, by bisection on :func:`t_two_sided_p`."""
    lo, hi = 0.0, 1e3
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_two_sided_p(mid, df) > 2 * (1 - q) else (lo, mid)
    return 0.5 * (lo + hi)


MIN_REPEATS = 3  # fewer paired repeats than this: "not enough repeats"
ALPHA = 0.05  # the paired t-test's level


def paired_effect(diffs: Sequence[float], alpha: float = ALPHA) -> dict[str, Any]:
    """The effect from paired same-seed differences d = variant - baseline: a two-sided paired t-test.

    "positive" / "negative" when p < ``alpha``, else "within noise"; below MIN_REPEATS pairs no
    test is made and the effect is "not enough repeats". Returns the mean difference, its 95 %
    t-interval, t, p and the number of pairs."""
    d = [float(x) for x in diffs if not math.isnan(float(x))]
    n = len(d)
    out: dict[str, Any] = {"diff": statistics.fmean(d) if d else float("nan"), "pairs": n, "t": float("nan"),
                           "p_value": float("nan"), "ci95": [float("nan"), float("nan")], "test": "paired t"}
    if n < MIN_REPEATS:
        out.update(effect="not enough repeats", note=f"{n} paired repeat(s), {MIN_REPEATS} needed for the test")
        return out
    mean, sd = out["diff"], statistics.stdev(d)
    se = sd / math.sqrt(n)
    if se == 0.0:
        t = 0.0 if mean == 0.0 else math.copysign(math.inf, mean)
    else:
        t = mean / se
    p = 1.0 if t == 0.0 else t_two_sided_p(t, n - 1)
    half = t_quantile(0.975, n - 1) * se
    out.update(t=t, p_value=p, ci95=[mean - half, mean + half], note="")
    out["effect"] = ("positive" if mean > 0 else "negative") if p < alpha else "within noise"
    return out


@dataclass
class Summary:
    """Final validation accuracy of one configuration over its repeats."""

    name: str
    finals: list[float]
    mode: str = "std"

    @property
    def n(self) -> int:
        return len(self.finals)

    @property
    def mean(self) -> float:
        return statistics.fmean(self.finals) if self.finals else float("nan")

    @property
    def spread(self) -> float:
        return spread(self.finals, self.mode)

    @property
    def min(self) -> float:
        return min(self.finals) if self.finals else float("nan")

    @property
    def max(self) -> float:
        return max(self.finals) if self.finals else float("nan")


def paired_diffs(runs: Sequence[RunRecord], name: str, baseline: str = "baseline") -> list[float]:
    """final(name, seed) - final(baseline, seed) for every seed both have, in seed order."""
    base = {r.seed: r.final for r in runs if r.config == baseline}
    var = {r.seed: r.final for r in runs if r.config == name}
    return [var[s] - base[s] for s in sorted(set(base) & set(var))]


def mean_curve(histories: Sequence[Sequence[float]], mode: str = "std") -> tuple[list[float], list[float], list[float]]:
    """Per epoch: mean, lower and upper band over the runs that reached that epoch (early stopping
    may end runs at different epochs). Band = mean +- std, or min..max."""
    n = max((len(h) for h in histories), default=0)
    mean, lo, hi = [], [], []
    for e in range(n):
        v = [float(h[e]) for h in histories if len(h) > e]
        m = statistics.fmean(v)
        if mode == "minmax":
            a, b = min(v), max(v)
        else:
            s = statistics.stdev(v) if len(v) > 1 else 0.0
            a, b = m - s, m + s
        mean.append(m)
        lo.append(a)
        hi.append(b)
    return mean, lo, hi


def effects_table(runs: Sequence[RunRecord], plan: Sequence[tuple[str, dict, Variant | None]],
                  cfg: SweepConfig) -> list[dict[str, Any]]:
    by = {name: Summary(name, [r.final for r in runs if r.config == name], cfg.spread) for name, _, _ in plan}
    rows = []
    for name, _, v in plan:
        s = by[name]
        secs = [r.seconds for r in runs if r.config == name]
        row = {"variant": name, "change": "" if v is None else change_text(v.overrides, cfg.baseline),
               "n": s.n, "mean": s.mean, "spread": s.spread, "spread_mode": cfg.spread, "min": s.min, "max": s.max,
               "seconds_per_run": statistics.fmean(secs) if secs else float("nan"),
               "thesis": "" if v is None else v.thesis}
        if v is None:
            row.update(diff=0.0, pairs=s.n, t=float("nan"), p_value=float("nan"), ci95=[0.0, 0.0], test="",
                       effect="baseline", note="")
        else:
            row.update(paired_effect(paired_diffs(runs, name)))
        rows.append(row)
    return rows
