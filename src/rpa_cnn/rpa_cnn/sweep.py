"""The thesis's one-at-a-time parameter study (Tables 5.5-5.7, Fig. 5.9) and a data-size study.

``sweep DATA_DIR --out DIR [--config sweep.yaml]`` trains the baseline (Table 5.5) and every
variant (Table 5.6: ONE knob changed each) ``repeats`` times with seeds ``seed, seed+1, ...``
(the same seeds for every variant, on the same fixed split), then writes

* ``curves.png``: mean validation accuracy per epoch with a band (min-max or +-std) per variant
  against the baseline, like Fig. 5.9;
* ``effects.json`` / ``effects.csv`` / ``effects.md`` and the printed table: each variant's final
  validation accuracy (mean +- spread, min, max) and its effect against the baseline (Table 5.7);
* ``runs/<variant>/seed<k>/``: each training run's history.csv/json and ``run.json`` (with
  ``--run-checkpoints`` also train's per-epoch checkpoint.pt and history.png); a run whose
  ``run.json`` matches its knobs and the exact split is reused, so an interrupted sweep resumes.

The effect rule (:func:`classify_effect`): with ``d = mean(variant) - mean(baseline)`` and
``noise = max(spread(variant), spread(baseline))``, the effect is "within noise" when
``|d| <= noise``, else "positive" or "negative". The spread is the sample standard deviation
(``spread: std``, the default) or half the min-max range (``spread: minmax``). With one repeat
there is no spread; the effect is still given by the sign, and marked as a single run.

``sweep DATA_DIR --data-size --sizes 50,100,250,500,1000`` trains the baseline on at most N
training images per class (the validation set stays the same for every N), ``repeats`` times
each, and writes ``datasize.{json,csv,md,png}``: the thesis's open question (7.2), how many
images per class are needed. Sizes above what the data set has are replaced by "all".
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from rpa_cnn.errors import CnnError

EFFECTS = ("positive", "negative", "within noise")

# Table 5.5 (baseline) and Table 5.6 (variants); ``thesis`` is Table 5.7's reported effect.
DEFAULT_CONFIG: dict[str, Any] = {
    "repeats": 3,
    "seed": 0,
    "spread": "std",
    "baseline": {"filter_size": 3, "filters": 32, "input_size": 32, "pool_size": 2, "batch_size": 16,
                 "epochs": 10},
    "variants": {
        "filter_4x4": {"filter_size": 4, "thesis": "negative"},
        "filters_64": {"filters": 64, "thesis": "positive"},
        "input_64": {"input_size": 64, "thesis": "positive"},
        "pool_4x4": {"pool_size": 4, "thesis": "negative"},
        "batch_32": {"batch_size": 32, "thesis": "negligible"},
    },
    "data_size": {"sizes": [50, 100, 250, 500, 1000]},
}
RESERVED = ("thesis", "label")


# ----------------------------------------------------------------------------------------------
# the effect rule and the statistics (pure, unit-tested with hand-made numbers)
# ----------------------------------------------------------------------------------------------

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


# ----------------------------------------------------------------------------------------------
# the configuration
# ----------------------------------------------------------------------------------------------

@dataclass
class Variant:
    name: str
    overrides: dict[str, Any]       # knob -> value, against the baseline
    thesis: str = ""                # Table 5.7's effect, for the comparison column
    label: str = ""


@dataclass
class SweepConfig:
    baseline: dict[str, Any]
    variants: list[Variant]
    repeats: int = 3
    seed: int = 0
    spread: str = "std"
    sizes: list[int] = field(default_factory=lambda: [50, 100, 250, 500, 1000])


def _knobs() -> tuple[set[str], set[str]]:
    from rpa_cnn.model import ModelConfig
    from rpa_cnn.train import TrainConfig

    return {f.name for f in fields(ModelConfig)}, {f.name for f in fields(TrainConfig)}


def _check_knobs(where: str, d: Any, allowed: set[str]) -> dict:
    """``d`` as a dict of knobs, all in ``allowed`` (or RESERVED); else a CnnError naming ``where``."""
    if not isinstance(d, dict):
        raise CnnError(f"sweep config: {where} must be a mapping of knob: value (got {type(d).__name__})")
    unknown = sorted(set(d) - allowed - set(RESERVED))
    if unknown:
        raise CnnError(f"sweep config: {where}: unknown knob(s) {', '.join(unknown)}; known: "
                       f"{', '.join(sorted(allowed))}")
    return dict(d)


def _variant_items(vraw: Any) -> list[tuple[str, Any]]:
    """(name, knobs) of a variants section: a mapping name: {knob: value}, or a list of
    {name: ..., knob: value}."""
    if isinstance(vraw, list):
        items = []
        for i, v in enumerate(vraw):
            if not isinstance(v, dict):
                raise CnnError(f"sweep config: variants[{i}] must be a mapping")
            d = dict(v)
            items.append((str(d.pop("name", f"variant_{i}")), d))
        return items
    if isinstance(vraw, dict):
        return [(str(k), v) for k, v in vraw.items()]
    raise CnnError("sweep config: variants must be a mapping of name: {knob: value}")


def _variants(vraw: Any, allowed: set[str]) -> list[Variant]:
    variants = []
    for name, v in _variant_items(vraw):
        d = _check_knobs(f"variant {name}", v, allowed)
        thesis, label = str(d.pop("thesis", "")), str(d.pop("label", ""))
        if not d:
            raise CnnError(f"sweep config: variant {name} changes nothing")
        if name == "baseline":
            raise CnnError("sweep config: 'baseline' is reserved; name the variant differently")
        variants.append(Variant(name, d, thesis, label))
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise CnnError(f"sweep config: duplicate variant names in {names}")
    return variants


def _run_settings(raw: dict) -> tuple[int, int, str, list[int]]:
    """(repeats, seed, spread mode, data sizes) of a sweep config, checked."""
    try:
        repeats = int(raw.get("repeats", DEFAULT_CONFIG["repeats"]))
        seed = int(raw.get("seed", DEFAULT_CONFIG["seed"]))
    except (TypeError, ValueError):
        raise CnnError("sweep config: repeats and seed must be integers") from None
    if repeats < 1:
        raise CnnError(f"sweep config: repeats must be >= 1 (got {repeats})")
    mode = str(raw.get("spread", "std"))
    if mode not in ("std", "minmax"):
        raise CnnError(f"sweep config: spread must be std or minmax (got {mode!r})")
    ds = raw.get("data_size", DEFAULT_CONFIG["data_size"]) or {}
    if not isinstance(ds, dict):
        raise CnnError("sweep config: data_size must be a mapping (sizes: [...])")
    return repeats, seed, mode, parse_sizes(ds.get("sizes", DEFAULT_CONFIG["data_size"]["sizes"]))


def parse_config(raw: dict | None) -> SweepConfig:
    """A SweepConfig from a YAML mapping; missing sections take the Table 5.5/5.6 defaults."""
    raw = dict(raw or {})
    known = {"repeats", "seed", "spread", "baseline", "variants", "data_size"}
    bad = sorted(set(raw) - known)
    if bad:
        raise CnnError(f"sweep config: unknown key(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
    model_keys, train_keys = _knobs()
    allowed = (model_keys | train_keys) - {"num_classes"}
    # the baseline section changes Table 5.5's knobs (the rest stay); a variants section replaces Table 5.6
    baseline = dict(DEFAULT_CONFIG["baseline"], **_check_knobs("baseline", raw.get("baseline") or {}, allowed))
    for k in RESERVED:
        baseline.pop(k, None)
    variants = _variants(raw.get("variants", DEFAULT_CONFIG["variants"]), allowed)
    return SweepConfig(baseline, variants, *_run_settings(raw))


def parse_sizes(v: Any) -> list[int]:
    if isinstance(v, str):
        v = [s for s in v.replace(" ", "").split(",") if s]
    try:
        sizes = sorted({int(s) for s in v})
    except (TypeError, ValueError):
        raise CnnError(f"data sizes must be integers (got {v!r})") from None
    if not sizes or sizes[0] < 1:
        raise CnnError(f"data sizes must be >= 1 (got {v!r})")
    return sizes


def load_config(path: str | Path | None) -> SweepConfig:
    if path is None:
        return parse_config(None)
    import yaml

    p = Path(path)
    if not p.is_file():
        raise CnnError(f"sweep config {p} not found")
    try:
        raw = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise CnnError(f"sweep config {p}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if raw is not None and not isinstance(raw, dict):
        raise CnnError(f"sweep config {p}: must be a mapping at the top level")
    return parse_config(raw)


def split_knobs(knobs: dict[str, Any], num_classes: int, channels: int | None = None):
    """(ModelConfig, TrainConfig) for a merged knob dict; validation errors are CnnError."""
    from rpa_cnn.model import ModelConfig
    from rpa_cnn.train import TrainConfig

    model_keys, train_keys = _knobs()
    m = {k: v for k, v in knobs.items() if k in model_keys}
    t = {k: v for k, v in knobs.items() if k in train_keys and k not in model_keys}
    m["num_classes"] = num_classes
    if channels is not None:
        m.setdefault("channels", channels)
    mcfg = ModelConfig.from_dict(m)
    from_dict = getattr(TrainConfig, "from_dict", None)
    try:
        tcfg = from_dict(t) if from_dict is not None else TrainConfig(**t)
    except TypeError as exc:
        raise CnnError(f"sweep config: bad training option: {exc}") from None
    return mcfg, tcfg


# ----------------------------------------------------------------------------------------------
# running
# ----------------------------------------------------------------------------------------------

Trainer = Callable[..., Any]   # train.train(model_cfg, train_cfg, split, out_dir=None, progress=True, log=print)


def _train_fn() -> Trainer:
    from rpa_cnn.train import train

    return train


def _history_rows(result: Any) -> list[dict[str, float]]:
    rows = []
    for h in result.history:
        row: dict[str, Any] = {}
        for k in ("epoch", "train_acc", "train_loss", "val_acc", "val_loss", "gain", "seconds"):
            v = getattr(h, k, None)
            row[k] = None if v is None else (int(v) if k == "epoch" else float(v))
        rows.append(row)
    return rows


@dataclass
class RunRecord:
    config: str          # variant name or "n=<size>"
    seed: int
    knobs: dict[str, Any]
    history: list[dict[str, float]]
    seconds: float
    stopped_early: bool = False
    reused: bool = False

    @property
    def final(self) -> float:
        return float(self.history[-1]["val_acc"]) if self.history else float("nan")

    @property
    def curve(self) -> list[float]:
        return [float(h["val_acc"]) for h in self.history]

    def to_dict(self) -> dict:
        return {"config": self.config, "seed": self.seed, "knobs": self.knobs, "history": self.history,
                "seconds": self.seconds, "stopped_early": self.stopped_early, "final_val_acc": self.final}


def split_id(split: Any) -> str:
    """A fingerprint of the exact split (classes, training and validation files): a finished run is
    reused only on the same data."""
    import hashlib

    h = hashlib.sha1()
    for part in (split.classes, split.train, split.val):
        for item in part:
            h.update(str(getattr(item, "path", item)).encode())
            h.update(str(getattr(item, "label", "")).encode())
        h.update(b"|")
    return h.hexdigest()[:16]


def _run_one(name: str, knobs: dict[str, Any], seed: int, split: Any, out_dir: Path | None, trainer: Trainer,
             channels: int | None, checkpoints: bool = False) -> RunRecord:
    knobs = dict(knobs, seed=seed)
    run_dir = out_dir / "runs" / name / f"seed{seed}" if out_dir is not None else None
    sig = json.loads(json.dumps(knobs, sort_keys=True, default=str))
    if run_dir is not None and (run_dir / "run.json").is_file():
        try:
            old = json.loads((run_dir / "run.json").read_text())
            if old.get("knobs") == sig and old.get("split_id") == split_id(split) and old.get("history"):
                return RunRecord(name, seed, sig, old["history"], float(old.get("seconds", 0.0)),
                                 bool(old.get("stopped_early", False)), reused=True)
        except (OSError, ValueError):
            pass
    mcfg, tcfg = split_knobs(knobs, len(split.classes), channels)
    t0 = time.perf_counter()
    # train.train with an out_dir writes a checkpoint and a plot after EVERY epoch (resume within a run);
    # the sweep resumes per run, so by default it writes only the final history (csv/json) of each run
    result = trainer(mcfg, tcfg, split, out_dir=run_dir if checkpoints else None, progress=False, log=None)
    secs = time.perf_counter() - t0
    if run_dir is not None and not checkpoints and hasattr(result, "history"):
        try:
            from rpa_cnn.train import write_history

            run_dir.mkdir(parents=True, exist_ok=True)
            write_history(result.history, run_dir, plot=False)
        except (TypeError, AttributeError):  # a stand-in trainer's history (tests)
            pass
    rec = RunRecord(name, seed, sig, _history_rows(result), secs, bool(getattr(result, "stopped_early", False)))
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        d = rec.to_dict()
        d.update(classes=list(split.classes), n_train=len(split.train), n_val=len(split.val), split_id=split_id(split))
        (run_dir / "run.json").write_text(json.dumps(d, indent=1))
    return rec


class _Progress:
    def __init__(self, total: int, enabled: bool, desc: str) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=desc, unit="run", dynamic_ncols=True)

    def start(self, what: str) -> None:
        if self.bar is not None:
            self.bar.set_description(what)

    def done(self, rec: RunRecord) -> None:
        if self.bar is not None:
            self.bar.set_postfix(val_acc=f"{rec.final:.3f}", s=f"{rec.seconds:.0f}", refresh=False)
            self.bar.update()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run_all(jobs: Iterable[tuple[str, str, dict[str, Any], Any]], n_jobs: int, seeds: Sequence[int], desc: str,
             progress: bool, out: Path | None, trainer: Trainer, channels: int | None,
             checkpoints: bool) -> list[RunRecord]:
    """Every job ``(label, config name, knobs, split)`` once per seed, in order, under one progress bar
    of ``n_jobs * len(seeds)`` runs. ``jobs`` is read lazily: a job's split is made when its turn comes."""
    bar = _Progress(n_jobs * len(seeds), progress, desc)
    runs: list[RunRecord] = []
    try:
        for label, name, knobs, split in jobs:
            for s in seeds:
                bar.start(f"{label} seed {s}")
                rec = _run_one(name, knobs, s, split, out, trainer, channels, checkpoints)
                runs.append(rec)
                bar.done(rec)
    finally:
        bar.close()
    return runs


@dataclass
class SweepResult:
    runs: list[RunRecord]
    rows: list[dict[str, Any]]          # the effects table, baseline first
    paths: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0


def run_sweep(cfg: SweepConfig, split: Any, out_dir: str | Path | None = None, progress: bool = True,
              trainer: Trainer | None = None, variants: Sequence[str] | None = None,
              overrides: dict[str, Any] | None = None, channels: int | None = None,
              checkpoints: bool = False) -> SweepResult:
    """Baseline + variants x repeats on ``split``; writes the table, JSON/CSV/MD and curves.png."""
    trainer = trainer or _train_fn()
    out = Path(out_dir) if out_dir is not None else None
    chosen = cfg.variants
    if variants is not None:
        unknown = sorted(set(variants) - {v.name for v in cfg.variants})
        if unknown:
            raise CnnError(f"unknown variant(s) {', '.join(unknown)}; the config has "
                           f"{', '.join(v.name for v in cfg.variants)}")
        chosen = [v for v in cfg.variants if v.name in set(variants)]
    base = dict(cfg.baseline, **(overrides or {}))
    plan = [("baseline", base, None)] + [(v.name, dict(base, **v.overrides), v) for v in chosen]
    # check every configuration before the first (long) training run
    for name, knobs, _ in plan:
        try:
            split_knobs(knobs, len(split.classes), channels)
        except CnnError as exc:
            raise CnnError(f"{name}: {exc}") from None
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    t0 = time.perf_counter()
    runs = _run_all(((name, name, knobs, split) for name, knobs, _ in plan), len(plan), seeds, "sweep", progress,
                    out, trainer, channels, checkpoints)
    rows = effects_table(runs, plan, cfg)
    res = SweepResult(runs, rows, seconds=time.perf_counter() - t0)
    if out is not None:
        res.paths = write_sweep(out, res, cfg, split)
    return res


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


def change_text(overrides: dict[str, Any], baseline: dict[str, Any]) -> str:
    return ", ".join(f"{k} {baseline.get(k, '(default)')} -> {v}" for k, v in overrides.items())


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:.1f}"


def format_table(rows: Sequence[dict[str, Any]], markdown: bool = False) -> str:
    sym = "std" if rows and rows[0]["spread_mode"] == "std" else "half range"
    head = ["variant", "change", "n", f"final val acc % (mean ± {sym})", "min-max %", "diff vs baseline (pp)",
            "effect", "Table 5.7", "s/run"]
    body = []
    for r in rows:
        eff = r["effect"] + (f" ({r['note']})" if r.get("note") else "")
        body.append([r["variant"], r["change"] or "-", str(r["n"]), f"{_pct(r['mean'])} ± {_pct(r['spread'])}",
                     f"{_pct(r['min'])}-{_pct(r['max'])}",
                     "-" if r["variant"] == "baseline" else f"{100 * r['diff']:+.1f} (noise {_pct(r['noise'])})",
                     eff, r["thesis"] or "-", f"{r['seconds_per_run']:.1f}"])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w[i]) for i, h in enumerate(head)), "  ".join("-" * x for x in w)]
    lines += ["  ".join(c.ljust(w[i]) for i, c in enumerate(b)) for b in body]
    return "\n".join(lines)


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    keys = list(rows[0]) if rows else []
    with path.open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=keys)
        wr.writeheader()
        wr.writerows(rows)


def _split_info(split: Any) -> dict[str, Any]:
    info = {"classes": list(split.classes), "n_train": len(split.train), "n_val": len(split.val),
            "root": str(getattr(split, "root", ""))}
    if getattr(split, "skipped", None):
        info["skipped"] = len(split.skipped)
    return info


def write_sweep(out: Path, res: SweepResult, cfg: SweepConfig, split: Any) -> dict[str, str]:
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "effects.json", "csv": out / "effects.csv", "md": out / "effects.md",
             "png": out / "curves.png"}
    doc = {"what": "one-at-a-time parameter study (thesis Tables 5.5-5.7), final = last-epoch validation accuracy",
           "effect_rule": "within noise if |mean(variant) - mean(baseline)| <= max(spread(variant), "
                          f"spread(baseline)); spread = {cfg.spread}",
           "repeats": cfg.repeats, "seeds": [cfg.seed + r for r in range(cfg.repeats)], "baseline": cfg.baseline,
           "dataset": _split_info(split), "table": res.rows, "runs": [r.to_dict() for r in res.runs],
           "seconds": res.seconds}
    paths["json"].write_text(json.dumps(doc, indent=1, default=str))
    _write_csv(paths["csv"], res.rows)
    paths["md"].write_text(f"Final validation accuracy over {cfg.repeats} repeat(s); spread = {cfg.spread}.\n\n"
                           + format_table(res.rows, markdown=True) + "\n")
    plot_curves(res.runs, [r["variant"] for r in res.rows], paths["png"], cfg.spread)
    return {k: str(v) for k, v in paths.items()}


def plot_curves(runs: Sequence[RunRecord], names: Sequence[str], path: Path, mode: str = "std") -> None:
    """Fig. 5.9: one panel per variant, its mean validation curve and band against the baseline's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    curves = {n: mean_curve([r.curve for r in runs if r.config == n], mode) for n in names}
    others = [n for n in names if n != "baseline"] or ["baseline"]
    cols = min(3, len(others))
    rows = math.ceil(len(others) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False, sharey=True)
    band = "min-max" if mode == "minmax" else "±1 std"
    for ax, name in zip(axes.flat, others, strict=False):
        for n, colour in [("baseline", "tab:gray")] + ([(name, "tab:blue")] if name != "baseline" else []):
            if n not in curves:
                continue
            m, lo, hi = curves[n]
            ep = list(range(1, len(m) + 1))
            ax.plot(ep, [100 * x for x in m], color=colour, marker="o", ms=3, label=n)
            ax.fill_between(ep, [max(0.0, 100 * x) for x in lo], [min(100.0, 100 * x) for x in hi], color=colour,
                            alpha=0.2)
        ax.set_title(name)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    for ax in axes[:, 0]:
        ax.set_ylabel("validation accuracy %")
    for ax in list(axes.flat)[len(others):]:
        ax.axis("off")
    n_rep = max((sum(1 for r in runs if r.config == n) for n in names), default=0)
    fig.suptitle(f"mean of {n_rep} run(s) per curve, band {band}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------
# data-size mode
# ----------------------------------------------------------------------------------------------

def effective_sizes(sizes: Sequence[int], available: int) -> tuple[list[int], list[int]]:
    """(sizes to run, sizes dropped): sizes above ``available`` per class are replaced by ``available``."""
    keep = sorted({s for s in sizes if s < available})
    dropped = sorted(s for s in sizes if s >= available)
    if dropped:
        keep.append(available)
    return keep, [s for s in dropped if s != available]


def run_data_size(cfg: SweepConfig, split: Any, out_dir: str | Path | None = None, progress: bool = True,
                  trainer: Trainer | None = None, sizes: Sequence[int] | None = None,
                  overrides: dict[str, Any] | None = None, channels: int | None = None,
                  checkpoints: bool = False) -> dict[str, Any]:
    """Baseline accuracy against training images per class (validation fixed); writes datasize.*."""
    trainer = trainer or _train_fn()
    out = Path(out_dir) if out_dir is not None else None
    counts = split.counts()["train"] if hasattr(split, "counts") else None
    per_class = min(counts.values()) if counts else len(split.train) // max(1, len(split.classes))
    run_sizes, dropped = effective_sizes(list(sizes or cfg.sizes), per_class)
    knobs = dict(cfg.baseline, **(overrides or {}))
    split_knobs(knobs, len(split.classes), channels)
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    t0 = time.perf_counter()
    jobs = ((f"n={n}", f"n{n}", knobs, split.limit(n, seed=cfg.seed) if n < per_class else split) for n in run_sizes)
    runs = _run_all(jobs, len(run_sizes), seeds, "data size", progress, out, trainer, channels, checkpoints)
    rows = []
    for n in run_sizes:
        summ = Summary(f"n{n}", [r.final for r in runs if r.config == f"n{n}"], cfg.spread)
        secs = [r.seconds for r in runs if r.config == f"n{n}"]
        rows.append({"per_class": n, "all": n == per_class, "n": summ.n, "mean": summ.mean, "spread": summ.spread,
                     "spread_mode": cfg.spread, "min": summ.min, "max": summ.max,
                     "seconds_per_run": statistics.fmean(secs)})
    res = {"rows": rows, "dropped_sizes": dropped, "available_per_class": per_class, "runs": runs,
           "seconds": time.perf_counter() - t0, "paths": {}}
    if out is not None:
        res["paths"] = write_data_size(out, res, cfg, split, knobs)
    return res


def format_data_size(rows: Sequence[dict[str, Any]], markdown: bool = False) -> str:
    head = ["images/class", "n", "final val acc % (mean ± spread)", "min-max %", "s/run"]
    body = [[f"{r['per_class']}{' (all)' if r['all'] else ''}", str(r["n"]),
             f"{_pct(r['mean'])} ± {_pct(r['spread'])}", f"{_pct(r['min'])}-{_pct(r['max'])}",
             f"{r['seconds_per_run']:.1f}"] for r in rows]
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
                         + ["| " + " | ".join(b) + " |" for b in body])
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    return "\n".join(["  ".join(h.ljust(w[i]) for i, h in enumerate(head)), "  ".join("-" * x for x in w)]
                     + ["  ".join(c.ljust(w[i]) for i, c in enumerate(b)) for b in body])


def write_data_size(out: Path, res: dict[str, Any], cfg: SweepConfig, split: Any, knobs: dict) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "datasize.json", "csv": out / "datasize.csv", "md": out / "datasize.md",
             "png": out / "datasize.png"}
    doc = {"what": "final validation accuracy against training images per class (validation set fixed)",
           "knobs": knobs, "repeats": cfg.repeats, "dataset": _split_info(split),
           "available_per_class": res["available_per_class"], "dropped_sizes": res["dropped_sizes"],
           "table": res["rows"], "runs": [r.to_dict() for r in res["runs"]], "seconds": res["seconds"]}
    paths["json"].write_text(json.dumps(doc, indent=1, default=str))
    _write_csv(paths["csv"], res["rows"])
    paths["md"].write_text(format_data_size(res["rows"], markdown=True) + "\n")
    rows = res["rows"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    x = [r["per_class"] for r in rows]
    m = [100 * r["mean"] for r in rows]
    if cfg.spread == "minmax":
        lo, hi = [100 * r["min"] for r in rows], [100 * r["max"] for r in rows]
    else:
        lo = [100 * (r["mean"] - r["spread"]) for r in rows]
        hi = [100 * (r["mean"] + r["spread"]) for r in rows]
    ax.plot(x, m, marker="o")
    ax.fill_between(x, [max(0.0, v) for v in lo], [min(100.0, v) for v in hi], alpha=0.25)
    for r in res["runs"]:
        ax.scatter(int(r.config[1:]), 100 * r.final, s=8, color="k", alpha=0.4)
    if len(x) > 1:
        from matplotlib.ticker import NullLocator

        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xticks(x)
    ax.set_xticklabels([str(v) for v in x])
    ax.set_xlabel("training images per class")
    ax.set_ylabel("final validation accuracy %")
    ax.set_title(f"{cfg.repeats} run(s) per size, band {'min-max' if cfg.spread == 'minmax' else '±1 std'}",
                 fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(paths["png"], dpi=110)
    plt.close(fig)
    return {k: str(v) for k, v in paths.items()}


# ----------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------

def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    import yaml

    out = {}
    for it in items:
        if "=" not in it:
            raise CnnError(f"--set expects KNOB=VALUE (got {it!r})")
        k, v = it.split("=", 1)
        try:
            out[k.strip().replace("-", "_")] = yaml.safe_load(v)
        except yaml.YAMLError:
            out[k.strip().replace("-", "_")] = v
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sweep", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data_dir", help="dataset folder (one sub-folder per class, PetImages/, or train/ + validation/)")
    p.add_argument("--out", "-o", required=True, help="output folder (tables, plots, one folder per run)")
    p.add_argument("--config", help="sweep YAML (baseline, variants, repeats, seed, spread, data_size.sizes); "
                                    "default: thesis Tables 5.5/5.6")
    p.add_argument("--repeats", type=int, help="training runs per configuration (default 3)")
    p.add_argument("--seed", type=int, help="first seed; repeat r uses seed + r")
    p.add_argument("--epochs", type=int, help="override the epochs of every configuration")
    p.add_argument("--spread", choices=("std", "minmax"), help="the +- figure and the band (default std)")
    p.add_argument("--variants", help="comma-separated subset of the variants to run")
    p.add_argument("--set", action="append", default=[], metavar="KNOB=VALUE",
                   help="override a baseline knob for every configuration (e.g. --set lr=0.0005); repeatable")
    p.add_argument("--quick", action="store_true", help="2 epochs, 2 repeats, <= 100 training images per class")
    p.add_argument("--data-size", action="store_true", help="accuracy against training images per class instead")
    p.add_argument("--sizes", help="images per class for --data-size (default 50,100,250,500,1000)")
    p.add_argument("--val-dir", help="explicit validation folder")
    p.add_argument("--val-fraction", type=float, default=0.2, help="validation share when splitting (default 0.2)")
    p.add_argument("--split-seed", type=int, default=0, help="seed of the train/validation split (default 0)")
    p.add_argument("--max-per-class", type=int, help="cap the training images per class (all runs)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--run-checkpoints", action="store_true",
                   help="let every run write train's per-epoch checkpoint.pt and history.png (slower; default: "
                        "only each run's history.csv/json)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _apply_counts(args: argparse.Namespace, cfg: SweepConfig, overrides: dict[str, Any]) -> None:
    """--repeats, --seed, --epochs, --threads and --spread into ``cfg`` and ``overrides``, checked."""
    if args.repeats is not None:
        if args.repeats < 1:
            raise CnnError(f"--repeats must be >= 1 (got {args.repeats})")
        cfg.repeats = args.repeats
    if args.seed is not None:
        cfg.seed = args.seed
    if args.epochs is not None:
        if args.epochs < 1:
            raise CnnError(f"--epochs must be >= 1 (got {args.epochs})")
        overrides["epochs"] = args.epochs
    if args.threads < 1:
        raise CnnError(f"--threads must be >= 1 (got {args.threads})")
    overrides["threads"] = args.threads
    if args.spread:
        cfg.spread = args.spread


def _cli_overrides(args: argparse.Namespace, cfg: SweepConfig) -> tuple[dict[str, Any], int | None]:
    """The command line applied to ``cfg``: (knob overrides for every configuration, max images per class)."""
    overrides = _parse_set(args.set)
    max_pc = args.max_per_class
    if args.quick:
        cfg.repeats = 2
        overrides.setdefault("epochs", 2)
        max_pc = min(max_pc or 100, 100)
    _apply_counts(args, cfg, overrides)
    model_keys, train_keys = _knobs()
    bad = sorted(set(overrides) - model_keys - train_keys)
    if bad:
        raise CnnError(f"--set: unknown knob(s) {', '.join(bad)}")
    if "epochs" in overrides:   # --epochs / --quick win over a variant's own epochs
        for v in cfg.variants:
            v.overrides.pop("epochs", None)
    return overrides, max_pc


def _main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = load_config(args.config)
    overrides, max_pc = _cli_overrides(args, cfg)
    variants = [s for s in args.variants.split(",") if s] if args.variants else None

    from rpa_cnn.data import find_dataset

    split = find_dataset(args.data_dir, val_dir=args.val_dir, val_fraction=args.val_fraction, seed=args.split_seed,
                         max_per_class=max_pc)
    print(f"sweep: dataset {split.report()}", file=sys.stderr)
    progress = not args.no_progress
    if args.data_size:
        sizes = parse_sizes(args.sizes) if args.sizes else cfg.sizes
        res = run_data_size(cfg, split, args.out, progress=progress, sizes=sizes, overrides=overrides,
                            checkpoints=args.run_checkpoints)
        print(format_data_size(res["rows"]))
        if res["dropped_sizes"]:
            print(f"sweep: sizes {res['dropped_sizes']} exceed the {res['available_per_class']} training images per "
                  f"class available; ran 'all' instead", file=sys.stderr)
        print(f"sweep: {len(res['runs'])} runs in {res['seconds']:.0f} s; wrote {', '.join(res['paths'].values())}")
        return 0
    res = run_sweep(cfg, split, args.out, progress=progress, variants=variants, overrides=overrides,
                    checkpoints=args.run_checkpoints)
    print(format_table(res.rows))
    reused = sum(r.reused for r in res.runs)
    print(f"sweep: {len(res.runs)} runs ({reused} reused from an earlier sweep) in {res.seconds:.0f} s; "
          f"wrote {', '.join(res.paths.values())}")
    if split.skipped:
        print(f"sweep: {len(split.skipped)} unreadable file(s) skipped, e.g. {split.skipped[0].path}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``sweep``: user mistakes end in one line and exit 2."""
    from rpa_common.cli import cli_main

    return cli_main(_main, argv, prog="sweep")


if __name__ == "__main__":
    sys.exit(main())
