"""``train``: train the thesis CNN on an image folder and export it (checkpoint, ONNX, TorchScript, metadata).

    ./rpa run rpa_cnn train DATA_DIR --out runs/x [--config cfg.yaml] [--filter-size 3 --filters 32
        --input-size 32 --pool-size 2 --batch-size 16 --epochs 10 ...]

A config file (YAML or JSON) has up to three sections, ``model`` (ModelConfig fields),
``train`` (TrainConfig fields) and ``data`` (``val_dir``, ``val_fraction``, ``max_per_class``);
flags given on the command line override it. Writes to ``--out``: history.csv/json/png,
checkpoint.pt (every epoch; ``--resume`` continues it), model.pt, model.onnx, model.ts and
model.json. User mistakes end in one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main, parse_cli_args

from rpa_cnn.errors import CnnError

MODEL_FLAGS = {"filter_size": int, "filters": int, "input_size": int, "pool_size": int, "depth": int, "dense": int,
               "dropout": float, "channels": int}
TRAIN_FLAGS = {"epochs": int, "batch_size": int, "lr": float, "optimizer": str, "seed": int, "threads": int,
               "early_stop_gain": float, "early_stop_patience": int, "steps_per_epoch": int, "weight_decay": float,
               "device": str}
DATA_FLAGS = {"val_dir": str, "val_fraction": float, "max_per_class": int}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="train", description="Train the thesis CNN (chapter 5) on an image folder and "
                                "export it for ONNX Runtime / TorchScript. Accuracy means validation accuracy.")
    p.add_argument("data", help="dataset folder: one sub-folder per class, Kaggle PetImages, or train/ + validation/")
    p.add_argument("--out", "-o", default=None, help="run folder (default runs/cnn_<time>)")
    p.add_argument("--config", "-c", default=None, help="YAML/JSON config with model/train/data sections")
    g = p.add_argument_group("model (thesis knobs first)")
    for k, t in MODEL_FLAGS.items():
        g.add_argument("--" + k.replace("_", "-"), type=t, default=None)
    g.add_argument("--batch-norm", action=argparse.BooleanOptionalAction, default=None)
    g = p.add_argument_group("training")
    for k, t in TRAIN_FLAGS.items():
        g.add_argument("--" + k.replace("_", "-"), type=t, default=None)
    g.add_argument("--augment", action=argparse.BooleanOptionalAction, default=None,
                   help="rotation/shift/zoom/shear/flip augmentation (default on)")
    g.add_argument("--restore-best", action=argparse.BooleanOptionalAction, default=None)
    g.add_argument("--resume", default=None, help="checkpoint.pt or a run folder to continue")
    g = p.add_argument_group("data")
    for k, t in DATA_FLAGS.items():
        g.add_argument("--" + k.replace("_", "-"), type=t, default=None)
    g = p.add_argument_group("transfer learning (rpa_cnn.transfer)")
    g.add_argument("--backbone", choices=("efficientnet_lite0",), default=None,
                   help="ImageNet-pretrained EfficientNet-Lite0 (weights in its wheel): frozen features + a trained "
                        "head; --input-size defaults to 224 here")
    g.add_argument("--fine-tune", dest="fine_tune_blocks", type=int, nargs="?", const=2, default=None, metavar="K",
                   help="then fine-tune the last K blocks (default 2 when given without K)")
    g.add_argument("--fine-tune-epochs", type=int, default=None)
    g.add_argument("--fine-tune-lr", type=float, default=None)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-export", action="store_true", help="skip ONNX/TorchScript export")
    p.add_argument("--json", action="store_true", help="print the final summary as JSON")
    return p


def load_config(path: str | None) -> dict:
    if path is None:
        return {}
    p = Path(path)
    if not p.is_file():
        raise CnnError(f"config file {p} does not exist")
    text = p.read_text()
    try:
        if p.suffix == ".json":
            cfg = json.loads(text)
        else:
            import yaml

            cfg = yaml.safe_load(text)
    except Exception as exc:
        raise CnnError(f"config file {p}: cannot parse it ({str(exc).splitlines()[0]})") from None
    cfg = cfg or {}
    if not isinstance(cfg, dict):
        raise CnnError(f"config file {p}: expected a mapping with model/train/data sections")
    unknown = sorted(set(cfg) - {"model", "train", "data"})
    if unknown:
        raise CnnError(f"config file {p}: unknown section(s) {', '.join(unknown)}; known: model, train, data")
    for k, v in cfg.items():
        if v is not None and not isinstance(v, dict):
            raise CnnError(f"config file {p}: section {k} must be a mapping")
    return {k: dict(v or {}) for k, v in cfg.items()}


def merged(args: argparse.Namespace) -> tuple[dict, dict, dict]:
    cfg = load_config(args.config)
    model, trn, data = cfg.get("model", {}), cfg.get("train", {}), cfg.get("data", {})
    for k in MODEL_FLAGS:
        if getattr(args, k) is not None:
            model[k] = getattr(args, k)
    if args.batch_norm is not None:
        model["batch_norm"] = args.batch_norm
    for k in TRAIN_FLAGS:
        if getattr(args, k) is not None:
            trn[k] = getattr(args, k)
    for k in ("augment", "restore_best"):
        if getattr(args, k) is not None:
            trn[k] = getattr(args, k)
    for k in DATA_FLAGS:
        if getattr(args, k) is not None:
            data[k] = getattr(args, k)
    unknown = sorted(set(data) - set(DATA_FLAGS))
    if unknown:
        raise CnnError(f"data config: unknown key(s) {', '.join(unknown)}; known: {', '.join(DATA_FLAGS)}")
    return model, trn, data


def run(args: argparse.Namespace) -> int:
    from rpa_cnn.data import find_dataset
    from rpa_cnn.model import ModelConfig
    from rpa_cnn.train import TrainConfig

    model_d, train_d, data_d = merged(args)
    if args.backbone:
        from rpa_cnn.transfer import run_cli

        return run_cli(args, model_d, train_d, data_d)
    model_cfg = ModelConfig.from_dict(model_d)
    train_cfg = TrainConfig.from_dict(train_d)
    out = Path(args.out or f"runs/cnn_{time.strftime('%Y%m%d-%H%M%S')}")
    split = find_dataset(args.data, val_dir=data_d.get("val_dir"), val_fraction=data_d.get("val_fraction", 0.2),
                         seed=train_cfg.seed, max_per_class=data_d.get("max_per_class"))
    model_cfg.num_classes = len(split.classes)
    model_cfg.validate()
    print(f"train: {split.report()}", file=sys.stderr)
    return train_and_export(args, model_cfg, train_cfg, split, out, data_d)


def train_and_export(args, model_cfg, train_cfg, split, out: Path, data_d: dict, model=None,
                     architecture: str = "thesis_cnn") -> int:
    """Train (a given ``model`` or the thesis CNN), write the run folder and export; hook for transfer learning."""
    from rpa_cnn.export import export
    from rpa_cnn.train import train

    def log(msg: str) -> None:
        print(msg, file=sys.stderr)

    res = train(model_cfg, train_cfg, split, out_dir=out, progress=not args.no_progress, resume=args.resume,
                model=model, log=log)
    (out / "config.json").write_text(json.dumps({"model": res.model_config, "train": res.train_config,
                                                 "data": {**data_d, "path": str(args.data)}}, indent=1) + "\n")
    metrics = {**res.metrics(), "skipped_files": res.skipped, "counts": split.counts()}
    paths = {}
    if not args.no_export:
        paths = export(res.model, res.classes, res.model_config, out, metrics=metrics, normalisation=res.normalisation,
                       architecture=architecture, input_size=model_cfg.input_size, channels=model_cfg.channels)
    f = res.final
    summary = {"out": str(out), "epochs": len(res.history), "val_acc": f.val_acc, "val_loss": f.val_loss,
               "best_val_acc": res.best.val_acc, "stopped_early": res.stopped_early, "skipped_files": res.skipped,
               "images_per_s": round(res.images_per_s, 1), "files": {k: str(v) for k, v in paths.items()}}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"train: {len(res.history)} epoch(s){' (stopped early)' if res.stopped_early else ''}, "
              f"validation accuracy {100 * f.val_acc:.1f} % (best {100 * res.best.val_acc:.1f} % at epoch "
              f"{res.best.epoch}), {res.images_per_s:.0f} img/s; run folder {out}"
              + (f"; model {paths['onnx']}" if "onnx" in paths else ""))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from rpa_common.memory import keep_large_buffers_unless_disabled

    keep_large_buffers_unless_disabled()  # decode and feature buffers reuse heap pages (rpa_common.memory)
    return cli_main(lambda a: run(parse_cli_args(build_parser(), a)), argv, prog="train")


if __name__ == "__main__":
    sys.exit(main())
