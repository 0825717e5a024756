"""The sweep's configuration: Tables 5.5/5.6 as defaults, the YAML file, and a knob dict split into
the model's and the training's settings."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from rpa_cnn.errors import CnnError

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



def change_text(overrides: dict[str, Any], baseline: dict[str, Any]) -> str:
    return ", ".join(f"{k} {baseline.get(k, '(default)')} -> {v}" for k, v in overrides.items())

