"""The ``sweep`` console script: the command line, applied to the configuration, then a sweep or a
data-size study."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from rpa_cnn.errors import CnnError
from rpa_cnn.sweep.config import SweepConfig, _knobs, load_config, parse_sizes
from rpa_cnn.sweep.report import format_data_size, format_table
from rpa_cnn.sweep.run import run_data_size, run_sweep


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


def _package_doc() -> str:
    import rpa_cnn.sweep

    return (rpa_cnn.sweep.__doc__ or "").split("\n\n")[0]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sweep", description=_package_doc(),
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
        _print_decode(res.get("decode_seconds"), res.get("warmup_seconds"), split)
        if res["dropped_sizes"]:
            print(f"sweep: sizes {res['dropped_sizes']} exceed the {res['available_per_class']} training images per "
                  f"class available; ran 'all' instead", file=sys.stderr)
        print(f"sweep: {len(res['runs'])} runs in {res['seconds']:.0f} s; wrote {', '.join(res['paths'].values())}")
        return 0
    res = run_sweep(cfg, split, args.out, progress=progress, variants=variants, overrides=overrides,
                    checkpoints=args.run_checkpoints)
    print(format_table(res.rows))
    _print_decode(res.decode_seconds, res.warmup_seconds, split)
    reused = sum(r.reused for r in res.runs)
    print(f"sweep: {len(res.runs)} runs ({reused} reused from an earlier sweep) in {res.seconds:.0f} s; "
          f"wrote {', '.join(res.paths.values())}")
    if split.skipped:
        print(f"sweep: {len(split.skipped)} unreadable file(s) skipped, e.g. {split.skipped[0].path}", file=sys.stderr)
    return 0


def _print_decode(seconds: float | None, warmup: float | None, split: Any) -> None:
    if seconds is not None:
        warm = "" if warmup is None else f" and warmed torch up in {warmup:.1f} s"
        print(f"sweep: decoded the {len(split.train) + len(split.val)} images once in {seconds:.1f} s{warm}, before "
              f"the timed runs (s/run is training only)")


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``sweep``: user mistakes end in one line and exit 2."""
    from rpa_common.cli import cli_main
    from rpa_common.memory import keep_large_buffers_unless_disabled

    keep_large_buffers_unless_disabled()  # decode and training buffers reuse heap pages (rpa_common.memory)
    return cli_main(_main, argv, prog="sweep")


if __name__ == "__main__":
    sys.exit(main())
