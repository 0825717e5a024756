"""The sweep's statistics: the spread of repeats, the effect rule and the mean curves (pure,
unit-tested with hand-made numbers)."""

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

EFFECTS = ("positive", "negative", "within noise")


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


def classify_effect(diff: float, noise: float) -> str:
    """'positive' / 'negative' when ``|diff| > noise``, else 'within noise' (the spread hides it)."""
    if math.isnan(diff):
        return "within noise"
    if abs(diff) <= noise:
        return "within noise"
    return "positive" if diff > 0 else "negative"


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


def compare(variant: Summary, baseline: Summary) -> dict[str, Any]:
    """The effect of a variant against the baseline: difference, noise, effect and a note."""
    diff = variant.mean - baseline.mean
    noise = max(variant.spread, baseline.spread)
    note = "single run: no spread estimate" if min(variant.n, baseline.n) < 2 else ""
    return {"diff": diff, "noise": noise, "effect": classify_effect(diff, noise), "note": note}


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
    base = by["baseline"]
    rows = []
    for name, _, v in plan:
        s = by[name]
        secs = [r.seconds for r in runs if r.config == name]
        row = {"variant": name, "change": "" if v is None else change_text(v.overrides, cfg.baseline),
               "n": s.n, "mean": s.mean, "spread": s.spread, "spread_mode": cfg.spread, "min": s.min, "max": s.max,
               "seconds_per_run": statistics.fmean(secs) if secs else float("nan"),
               "thesis": "" if v is None else v.thesis}
        if v is None:
            row.update(diff=0.0, noise=s.spread, effect="baseline", note="")
        else:
            row.update(compare(s, base))
        rows.append(row)
    return rows
