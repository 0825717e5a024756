"""Running the sweep: every configuration once per seed (resumable per run), the effects table, and
the data-size mode's runs."""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rpa_cnn.errors import CnnError
from rpa_cnn.sweep.config import SweepConfig, split_knobs
from rpa_cnn.sweep.report import write_data_size, write_sweep
from rpa_cnn.sweep.stats import Summary, effects_table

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
    decode_seconds: float | None = None  # the one-time decode before the timed runs (None: nothing to decode)
    warmup_seconds: float | None = None  # torch's first-use cost, paid before the timed runs (None: not torch)


def warm_decode(split: Any, configs: Iterable[dict[str, Any]], channels: int | None = None) -> float | None:
    """Decode (and cache) every image at each input size and channel count the configurations use,
    before the first timed run, so s/run measures training only; the seconds it took, or None when
    the split has no decode cache (a stand-in)."""
    if not hasattr(split, "arrays"):
        return None
    shapes: dict[tuple[int, int], int] = {}
    for knobs in configs:
        mcfg, tcfg = split_knobs(knobs, len(split.classes), channels)
        shapes.setdefault((int(mcfg.input_size), int(mcfg.channels)), int(getattr(tcfg, "threads", 1)))
    t0 = time.perf_counter()
    for (size, ch), threads in shapes.items():
        for which in ("train", "val"):
            split.arrays(which, size, ch, threads=threads)
    return time.perf_counter() - t0


def warm_torch(knobs: dict[str, Any], num_classes: int, channels: int | None = None) -> float:
    """One forward, backward and optimizer step of the configuration's model on zeros, thrown away: torch's
    first-use cost (about 2.5 s here, against 0.07 s for a whole later run) would otherwise land in the
    first timed run. Returns its seconds."""
    import torch

    from rpa_cnn.model import build_model
    from rpa_cnn.train import _optimizer

    mcfg, tcfg = split_knobs(knobs, num_classes, channels)
    t0 = time.perf_counter()
    model = build_model(mcfg).train()
    opt = _optimizer(model.parameters(), tcfg)
    x = torch.zeros(2, mcfg.channels, mcfg.input_size, mcfg.input_size)
    loss = torch.nn.functional.cross_entropy(model(x), torch.zeros(2, dtype=torch.long))
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def run_sweep(cfg: SweepConfig, split: Any, out_dir: str | Path | None = None, progress: bool = True,
              trainer: Trainer | None = None, variants: Sequence[str] | None = None,
              overrides: dict[str, Any] | None = None, channels: int | None = None,
              checkpoints: bool = False) -> SweepResult:
    """Baseline + variants x repeats on ``split``; writes the table, JSON/CSV/MD and curves.png."""
    real = trainer is None  # the default trainer is train.train: warm torch up before timing it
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
    decode_s = warm_decode(split, (knobs for _, knobs, _ in plan), channels)
    warm_s = warm_torch(base, len(split.classes), channels) if real else None
    runs = _run_all(((name, name, knobs, split) for name, knobs, _ in plan), len(plan), seeds, "sweep", progress,
                    out, trainer, channels, checkpoints)
    rows = effects_table(runs, plan, cfg)
    res = SweepResult(runs, rows, seconds=time.perf_counter() - t0, decode_seconds=decode_s, warmup_seconds=warm_s)
    if out is not None:
        res.paths = write_sweep(out, res, cfg, split)
    return res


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
    real = trainer is None
    trainer = trainer or _train_fn()
    out = Path(out_dir) if out_dir is not None else None
    counts = split.counts()["train"] if hasattr(split, "counts") else None
    per_class = min(counts.values()) if counts else len(split.train) // max(1, len(split.classes))
    run_sizes, dropped = effective_sizes(list(sizes or cfg.sizes), per_class)
    knobs = dict(cfg.baseline, **(overrides or {}))
    split_knobs(knobs, len(split.classes), channels)
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    t0 = time.perf_counter()
    decode_s = warm_decode(split, [knobs], channels)  # the limited splits share the full split's cache
    warm_s = warm_torch(knobs, len(split.classes), channels) if real else None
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
           "seconds": time.perf_counter() - t0, "decode_seconds": decode_s,
           "warmup_seconds": warm_s, "paths": {}}
    if out is not None:
        res["paths"] = write_data_size(out, res, cfg, split, knobs)
    return res

