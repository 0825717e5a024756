"""Training the CNN: per-epoch metrics, the gain, early stopping, checkpoints and resume.

Accuracy here is always VALIDATION accuracy unless called ``train_acc`` (the thesis does not
say which it plotted). ``train_acc``/``train_loss`` are running means over the epoch's batches
(augmented, dropout on: Keras' convention); ``val_acc``/``val_loss`` are measured after the
epoch on the un-augmented validation set in eval mode. ``gain`` is val_acc minus the previous
epoch's val_acc (None for the first epoch); it is the dashed curve of thesis Fig. 5.8 and the
early-stopping signal of its future work (7.2).
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from rpa_cnn.data import Augment, DatasetSplit, batches, channel_stats, set_threads, to_tensor
from rpa_cnn.errors import CnnError
from rpa_cnn.model import ModelConfig, build_model

OPTIMIZERS = ("adam", "sgd", "adamw")


@dataclass
class TrainConfig:
    epochs: int = 10
    batch_size: int = 16
    lr: float = 1e-3
    optimizer: str = "adam"
    seed: int = 0
    threads: int = 1
    augment: bool | dict = True  # True = Augment() defaults, a dict = Augment fields, False = none
    early_stop_gain: float | None = None  # stop when val-accuracy gain < this (after patience epochs)
    early_stop_patience: int = 1  # how many epochs in a row the gain must stay below the threshold
    steps_per_epoch: int | None = None  # None = one pass over the training set
    weight_decay: float = 0.0
    restore_best: bool = False  # at the end, load the weights of the best val_acc epoch
    device: str = "auto"  # "auto" (cuda when present), "cpu", "cuda"
    normalise: str = "dataset"  # "dataset": per-channel mean/std of the training images; "none": 0/1

    def validate(self) -> TrainConfig:
        for name in ("epochs", "batch_size", "threads", "early_stop_patience"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise CnnError(f"train config: {name} must be a positive integer, got {v!r}")
        if self.steps_per_epoch is not None and (not isinstance(self.steps_per_epoch, int) or self.steps_per_epoch < 1):
            raise CnnError(f"train config: steps_per_epoch must be a positive integer, got {self.steps_per_epoch!r}")
        if not (isinstance(self.lr, int | float) and self.lr > 0 and math.isfinite(self.lr)):
            raise CnnError(f"train config: lr must be a positive number, got {self.lr!r}")
        if self.optimizer not in OPTIMIZERS:
            raise CnnError(f"train config: optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise CnnError(f"train config: device must be auto, cpu or cuda, got {self.device!r}")
        if self.normalise not in ("dataset", "none"):
            raise CnnError(f"train config: normalise must be 'dataset' or 'none', got {self.normalise!r}")
        self.augmenter()
        return self

    def augmenter(self) -> Augment | None:
        if self.augment is False or self.augment is None:
            return None
        if self.augment is True:
            return Augment()
        if isinstance(self.augment, dict):
            return Augment.from_dict(self.augment)
        raise CnnError(f"train config: augment must be true, false or a mapping, got {self.augment!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        if not isinstance(d, dict):
            raise CnnError(f"train config must be a mapping, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise CnnError(f"train config: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        kw = dict(d)
        try:
            for k in ("epochs", "batch_size", "seed", "threads", "early_stop_patience"):
                if k in kw and kw[k] is not None:
                    kw[k] = _as_int(kw[k])
            if kw.get("steps_per_epoch") is not None:
                kw["steps_per_epoch"] = _as_int(kw["steps_per_epoch"])
            for k in ("lr", "weight_decay"):
                if k in kw and kw[k] is not None:
                    kw[k] = float(kw[k])
            if kw.get("early_stop_gain") is not None:
                kw["early_stop_gain"] = float(kw["early_stop_gain"])
        except (TypeError, ValueError) as exc:
            raise CnnError(f"train config: bad value ({exc})") from None
        return cls(**{k: v for k, v in kw.items() if v is not None or k == "early_stop_gain"}).validate()


def _as_int(v) -> int:
    if isinstance(v, float) and not v.is_integer():
        raise ValueError(f"{v} is not an integer")
    return int(v)


@dataclass
class EpochMetrics:
    epoch: int
    train_acc: float
    train_loss: float
    val_acc: float
    val_loss: float
    gain: float | None
    seconds: float


@dataclass
class TrainResult:
    history: list[EpochMetrics]
    model: object  # torch.nn.Module, in eval mode, on the CPU
    classes: list[str]
    stopped_early: bool
    normalisation: dict = field(default_factory=dict)  # {"mean": [...], "std": [...]} applied to x / 255
    model_config: dict = field(default_factory=dict)
    train_config: dict = field(default_factory=dict)
    skipped: int = 0
    images_per_s: float = 0.0  # training throughput (augmentation + forward + backward), mean over epochs

    @property
    def final(self) -> EpochMetrics:
        return self.history[-1]

    @property
    def best(self) -> EpochMetrics:
        return max(self.history, key=lambda m: m.val_acc)

    def metrics(self) -> dict:
        """The summary stored in model.json."""
        f, b = self.final, self.best
        return {"epochs": len(self.history), "val_acc": f.val_acc, "val_loss": f.val_loss, "train_acc": f.train_acc,
                "train_loss": f.train_loss, "best_val_acc": b.val_acc, "best_epoch": b.epoch,
                "stopped_early": self.stopped_early, "accuracy_means": "validation accuracy",
                "images_per_s": self.images_per_s}


def _device(name: str):
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise CnnError("train config: device cuda requested but no CUDA device is available")
    return torch.device(name)


def _optimizer(params, cfg: TrainConfig):
    import torch

    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(params, lr=cfg.lr, momentum=0.9, weight_decay=cfg.weight_decay)


def evaluate(model, x: np.ndarray, y: np.ndarray, mean, std, batch_size: int = 256, device=None) -> tuple[float, float]:
    """(accuracy, mean cross-entropy loss) of ``model`` on uint8 images ``x`` with labels ``y``."""
    import torch
    import torch.nn.functional as F

    was = model.training
    model.eval()
    correct, loss_sum = 0, 0.0
    with torch.inference_mode():
        for i in range(0, len(x), batch_size):
            xb = to_tensor(x[i:i + batch_size], mean, std)
            yb = torch.from_numpy(y[i:i + batch_size])
            if device is not None:
                xb, yb = xb.to(device), yb.to(device)
            out = model(xb)
            loss_sum += float(F.cross_entropy(out, yb, reduction="sum"))
            correct += int((out.argmax(1) == yb).sum())
    model.train(was)
    n = max(1, len(x))
    return correct / n, loss_sum / n


def _checkpoint_path(resume: str | os.PathLike) -> Path:
    p = Path(resume)
    if p.is_dir():
        p = p / "checkpoint.pt"
    if not p.is_file():
        raise CnnError(f"resume: no checkpoint at {p}")
    return p


def _model_config_for(model_cfg: ModelConfig, split: DatasetSplit, checked: bool) -> ModelConfig:
    """A copy of ``model_cfg`` with the dataset's number of classes (validated when ``checked``)."""
    model_cfg = copy.copy(model_cfg)
    if model_cfg.num_classes != len(split.classes):
        model_cfg.num_classes = len(split.classes)
    if checked:
        model_cfg.validate()
    return model_cfg


def _load_split(split: DatasetSplit, size: int, ch: int, train_cfg: TrainConfig, progress: bool,
                log) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list, list]:
    """(train images, labels, validation images, labels, normalisation mean, std) of ``split``."""
    xtr, ytr = split.arrays("train", size, ch, threads=train_cfg.threads, progress=progress)
    xva, yva = split.arrays("val", size, ch, threads=train_cfg.threads, progress=progress)
    split.check_usable(ytr, yva)
    if split.skipped and log:
        log(f"train: skipped {len(split.skipped)} unreadable file(s), e.g. {split.skipped[0].path} "
            f"({split.skipped[0].reason})")
    if train_cfg.normalise == "dataset":
        mean, std = channel_stats(xtr)
    else:
        mean, std = [0.0] * ch, [1.0] * ch
    return xtr, ytr, xva, yva, mean, std


def _check_outputs(model, ch: int, size: int, n_classes: int) -> None:
    """A CnnError unless ``model`` maps [N, ch, size, size] to [N, n_classes] (it is left in eval mode)."""
    import torch

    model.eval()
    with torch.no_grad():
        probe = model(torch.zeros(2, ch, size, size))
    if tuple(probe.shape) != (2, n_classes):
        raise CnnError(f"train: the model gives outputs of shape {tuple(probe.shape[1:])} but the dataset has "
                       f"{n_classes} classes")


def _resume(resume: str | os.PathLike, device, split: DatasetSplit, model_cfg: ModelConfig, model, opt, rng,
            log) -> tuple[list[EpochMetrics], list, list, float, dict | None]:
    """Load a checkpoint into ``model``, ``opt`` and the random generators: (history, mean, std,
    best val_acc, best weights)."""
    import torch

    ck = torch.load(_checkpoint_path(resume), map_location=device, weights_only=False)
    if ck.get("classes") != split.classes:
        raise CnnError(f"resume: the checkpoint's classes {ck.get('classes')} differ from the dataset's "
                       f"{split.classes}")
    if ck.get("model_config") != model_cfg.to_dict():
        raise CnnError("resume: the checkpoint was trained with a different model config "
                       f"({ck.get('model_config')})")
    model.load_state_dict(ck["state_dict"])
    opt.load_state_dict(ck["optimizer"])
    history = [EpochMetrics(**m) for m in ck["history"]]
    rng.bit_generator.state = ck["numpy_rng"]
    torch.set_rng_state(ck["torch_rng"])
    mean, std = ck["normalisation"]["mean"], ck["normalisation"]["std"]
    best_acc = max((m.val_acc for m in history), default=-1.0)
    if log:
        log(f"train: resumed from epoch {len(history)} of {ck.get('train_config', {}).get('epochs')}")
    return history, mean, std, best_acc, ck.get("best_state")


@dataclass
class _EarlyStop:
    """Early stopping: the val-accuracy gain below ``min_gain`` for ``patience`` epochs in a row."""

    min_gain: float | None
    patience: int
    epochs: int
    below: int = 0  # epochs in a row below min_gain so far

    @classmethod
    def after(cls, history: list[EpochMetrics], cfg: TrainConfig) -> _EarlyStop:
        """The state after the epochs of ``history`` (a resumed run)."""
        stop = cls(cfg.early_stop_gain, cfg.early_stop_patience, cfg.epochs)
        if stop.min_gain is not None:
            for m in history:
                stop.below = stop.below + 1 if (m.gain is not None and m.gain < stop.min_gain) else 0
        return stop

    def update(self, gain: float | None, epoch: int) -> bool:
        """Count epoch ``epoch``'s gain; True when training stops after it."""
        if self.min_gain is None or gain is None:
            return False
        self.below = self.below + 1 if gain < self.min_gain else 0
        return self.below >= self.patience and epoch < self.epochs


def _measure_epoch(epoch: int, counts: tuple[int, int, float], t0: float, model, xva: np.ndarray, yva: np.ndarray,
                   mean, std, device, history: list[EpochMetrics], lr: float) -> EpochMetrics:
    """The metrics of epoch ``epoch`` from its training ``counts`` (correct, seen, loss sum), the
    validation set and the previous epoch; a CnnError when the loss diverged."""
    correct, seen, loss_sum = counts
    if not math.isfinite(loss_sum):
        raise CnnError(f"train: the loss diverged (not finite) in epoch {epoch}; lower the learning rate (lr {lr})")
    val_acc, val_loss = evaluate(model, xva, yva, mean, std, device=device)
    gain = None if not history else val_acc - history[-1].val_acc
    return EpochMetrics(epoch, correct / max(1, seen), loss_sum / max(1, seen), val_acc, val_loss, gain,
                        time.perf_counter() - t0)


def _log_epoch(log, m: EpochMetrics, epochs: int) -> None:
    if log:
        g = "" if m.gain is None else f", gain {m.gain:+.4f}"
        log(f"epoch {m.epoch}/{epochs}: train acc {m.train_acc:.4f} loss {m.train_loss:.4f}, "
            f"val acc {m.val_acc:.4f} loss {m.val_loss:.4f}{g}, {m.seconds:.1f} s")


def _train_epoch(model, opt, xtr: np.ndarray, ytr: np.ndarray, n_batches: int, train_cfg: TrainConfig, rng, aug,
                 mean, std, device, desc: str | None) -> tuple[int, int, float, float]:
    """One epoch of training (a tqdm bar named ``desc``; None: no bar): (correct, seen, loss sum,
    images per second)."""
    import torch
    import torch.nn.functional as F

    bar = None
    if desc is not None:
        from tqdm import tqdm
        bar = tqdm(total=n_batches, desc=desc, unit="batch", leave=False)
    correct = seen = 0
    loss_sum = 0.0
    t_train = time.perf_counter()
    for xb_raw, yb_np in batches(xtr, ytr, train_cfg.batch_size, rng, n_batches):
        xb_np = aug(xb_raw, rng) if aug is not None else xb_raw
        xb = to_tensor(xb_np, mean, std).to(device)
        yb = torch.from_numpy(yb_np).to(device)
        opt.zero_grad(set_to_none=True)
        logits = model(xb)
        loss = F.cross_entropy(logits, yb)
        loss.backward()
        opt.step()
        n = len(yb_np)
        loss_sum += float(loss.detach()) * n
        correct += int((logits.detach().argmax(1) == yb).sum())
        seen += n
        if bar is not None:
            bar.update()
            bar.set_postfix(loss=f"{loss_sum / seen:.3f}", acc=f"{correct / seen:.3f}", refresh=False)
    if bar is not None:
        bar.close()
    return correct, seen, loss_sum, seen / max(1e-9, time.perf_counter() - t_train)


def _save_checkpoint(out: Path, model, opt, history: list[EpochMetrics], rng, normalisation: dict,
                     split: DatasetSplit, model_cfg: ModelConfig, train_cfg: TrainConfig, best_state) -> None:
    """checkpoint.pt (all that resume needs) and the history files in ``out``."""
    import torch

    torch.save({"state_dict": model.state_dict(), "optimizer": opt.state_dict(),
                "history": [asdict(h) for h in history], "numpy_rng": rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "normalisation": normalisation,
                "classes": split.classes, "model_config": model_cfg.to_dict(),
                "train_config": train_cfg.to_dict(), "best_state": best_state},
               out / "checkpoint.pt")
    write_history(history, out)


def train(model_cfg: ModelConfig, train_cfg: TrainConfig, split: DatasetSplit, out_dir: str | os.PathLike | None = None,
          progress: bool = True, resume: str | os.PathLike | None = None, model=None, log=print) -> TrainResult:
    """Train ``model_cfg`` (or a given ``model``, e.g. a transfer backbone) on ``split``.

    With ``out_dir``: writes history.csv, history.json, history.png and checkpoint.pt after every
    epoch. ``resume`` (a checkpoint file or a run folder) continues up to ``train_cfg.epochs``.
    ``model``: a ready nn.Module taking [N, C, input_size, input_size] and returning logits
    (the model config still gives input_size, channels and num_classes).
    """
    import torch

    train_cfg.validate()
    model_cfg = _model_config_for(model_cfg, split, checked=model is None)
    set_threads(train_cfg.threads)
    device = _device(train_cfg.device)
    size, ch = model_cfg.input_size, model_cfg.channels
    xtr, ytr, xva, yva, mean, std = _load_split(split, size, ch, train_cfg, progress, log)

    torch.manual_seed(train_cfg.seed)
    rng = np.random.default_rng(train_cfg.seed)
    if model is None:
        model = build_model(model_cfg)
    _check_outputs(model, ch, size, len(split.classes))
    model = model.to(device)
    opt = _optimizer([p for p in model.parameters() if p.requires_grad], train_cfg)
    history: list[EpochMetrics] = []
    best_state, best_acc = None, -1.0
    if resume is not None:
        history, mean, std, best_acc, best_state = _resume(resume, device, split, model_cfg, model, opt, rng, log)

    aug = train_cfg.augmenter()
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    n_batches = train_cfg.steps_per_epoch or math.ceil(len(xtr) / train_cfg.batch_size)
    stop = _EarlyStop.after(history, train_cfg)
    stopped_early = False
    rates = []
    model.train()
    for epoch in range(len(history) + 1, train_cfg.epochs + 1):
        t0 = time.perf_counter()
        *counts, rate = _train_epoch(model, opt, xtr, ytr, n_batches, train_cfg, rng, aug, mean, std, device,
                                     f"epoch {epoch}/{train_cfg.epochs}" if progress else None)
        rates.append(rate)
        m = _measure_epoch(epoch, tuple(counts), t0, model, xva, yva, mean, std, device, history, train_cfg.lr)
        history.append(m)
        if m.val_acc > best_acc:
            best_acc = m.val_acc
            if train_cfg.restore_best:
                best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
        _log_epoch(log, m, train_cfg.epochs)
        stopped_early = stop.update(m.gain, epoch)
        if out is not None:
            _save_checkpoint(out, model, opt, history, rng, {"mean": mean, "std": std}, split, model_cfg, train_cfg,
                             best_state)
        if stopped_early:
            if log:
                log(f"train: early stop after epoch {epoch}: val-accuracy gain stayed below "
                    f"{stop.min_gain} for {stop.below} epoch(s)")
            break
    if train_cfg.restore_best and best_state is not None:
        model.load_state_dict(best_state)
    model = model.cpu().eval()
    return TrainResult(history, model, list(split.classes), stopped_early, {"mean": list(mean), "std": list(std)},
                       model_cfg.to_dict(), train_cfg.to_dict(), len(split.skipped),
                       float(np.mean(rates)) if rates else 0.0)


HISTORY_FIELDS = [f.name for f in fields(EpochMetrics)]


def write_history(history: list[EpochMetrics], out_dir: str | os.PathLike, plot: bool = True) -> dict[str, Path]:
    """history.csv, history.json and (with plot) history.png like thesis Fig. 5.8."""
    out = Path(out_dir)
    paths = {"csv": out / "history.csv", "json": out / "history.json"}
    with open(paths["csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HISTORY_FIELDS)
        for m in history:
            w.writerow(["" if getattr(m, k) is None else (f"{getattr(m, k):.6g}" if isinstance(getattr(m, k), float)
                                                         else getattr(m, k)) for k in HISTORY_FIELDS])
    paths["json"].write_text(json.dumps({"accuracy_means": "validation accuracy (val_acc); train_acc is the "
                                                           "running mean over the epoch's augmented batches",
                                         "history": [asdict(m) for m in history]}, indent=1) + "\n")
    if plot:
        paths["png"] = plot_history(history, out / "history.png")
    return paths


def plot_history(history: list[EpochMetrics], path: str | os.PathLike, title: str | None = None) -> Path:
    """Accuracy per epoch (validation solid, training dotted) and the gain dashed, like thesis Fig. 5.8."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [m.epoch for m in history]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.plot(ep, [100 * m.val_acc for m in history], "o-", label="validation accuracy")
    ax.plot(ep, [100 * m.train_acc for m in history], ":", color="grey", label="training accuracy")
    gx = [m.epoch for m in history if m.gain is not None]
    ax.plot(gx, [100 * m.gain for m in history if m.gain is not None], "--", color="C1", label="gain")
    ax.axhline(0, color="black", lw=0.5)
    ax.set_xlabel("epoch")
    ax.set_ylabel("%")
    ax.set_xticks(ep)
    ax.grid(alpha=0.3)
    ax.legend(loc="center right")
    ax.set_title(title or "accuracy per epoch and epoch-to-epoch gain")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
