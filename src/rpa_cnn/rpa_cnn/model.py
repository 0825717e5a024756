"""The thesis's CNN (chapter 5) as a PyTorch model with exactly its knobs.

The thesis (Table 5.5) names four knobs: filter size, number of filters, input size and
pooling size. It leaves the rest open; the choices made here (see the package README):

* the common two-block template: ``depth`` x (conv ``filter_size`` x ``filter_size``,
  ``filters`` channels, "valid" padding as Keras' default, ReLU, max-pool ``pool_size``),
  then flatten, dense ``dense`` (128) + ReLU, optional dropout, and a linear output of
  ``num_classes`` LOGITS (softmax + cross-entropy; binary is the two-class case);
* optional batch norm after every conv and the dense layer (``batch_norm``);
* He (Kaiming) initialisation of conv and dense weights with zero biases. PyTorch's default
  init is smaller; with it the 64x64 / 64-filter model at Adam lr 1e-3 can sit at chance for
  epochs (issue 11). He init + zero-mean normalised inputs is the documented default fix;
  ``batch_norm=True`` is the stronger option.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from rpa_cnn.errors import CnnError


@dataclass
class ModelConfig:
    """The model's shape. Defaults = thesis Table 5.5 baseline (3x3, 32 filters, 32x32, 2x2 pool)."""

    filter_size: int = 3
    filters: int = 32
    input_size: int = 32
    pool_size: int = 2
    depth: int = 2
    dense: int = 128
    dropout: float = 0.0
    batch_norm: bool = False
    num_classes: int = 2
    channels: int = 3

    def feature_sizes(self) -> list[int]:
        """Spatial size after each conv and each pool, e.g. [30, 15, 13, 6] for the default."""
        sizes = []
        s = self.input_size
        for _ in range(self.depth):
            s = s - self.filter_size + 1
            sizes.append(s)
            s = s // self.pool_size
            sizes.append(s)
        return sizes

    def validate(self) -> ModelConfig:
        """Raise CnnError for a config that cannot be built; return self."""
        for name in ("filter_size", "filters", "input_size", "pool_size", "depth", "dense", "num_classes"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise CnnError(f"model config: {name} must be a positive integer, got {v!r}")
        if self.channels not in (1, 3):
            raise CnnError(f"model config: channels must be 1 (mono) or 3 (BGR), got {self.channels!r}")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise CnnError(f"model config: dropout must be in [0, 1), got {self.dropout!r}")
        if self.num_classes < 2:
            raise CnnError(f"model config: num_classes must be at least 2, got {self.num_classes}")
        s = self.input_size
        for i in range(self.depth):
            if s < self.filter_size:
                raise CnnError(
                    f"model config: a {self.filter_size}x{self.filter_size} conv in block {i + 1} needs at least "
                    f"{self.filter_size} px but only {s} are left at input {self.input_size} with pool "
                    f"{self.pool_size} and depth {self.depth}; reduce depth or pool size, or raise input size")
            s = s - self.filter_size + 1
            if s < self.pool_size:
                raise CnnError(
                    f"model config: a {self.pool_size}x{self.pool_size} pool in block {i + 1} needs at least "
                    f"{self.pool_size} px but only {s} are left at input {self.input_size} with depth {self.depth}"
                    f"; reduce depth or pool size, or raise input size")
            s = s // self.pool_size
        return self

    def flat_features(self) -> int:
        s = self.feature_sizes()[-1] if self.depth else self.input_size
        return self.filters * s * s

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Build from a dict; unknown keys are a CnnError (a typo must not be ignored)."""
        if not isinstance(d, dict):
            raise CnnError(f"model config must be a mapping, got {type(d).__name__}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise CnnError(f"model config: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
        kw = {}
        for k, raw in d.items():
            if raw is not None:
                kw[k] = _coerce(k, raw, known[k].type)
        return cls(**kw).validate()


def _coerce(k: str, v, t):
    try:
        if t in ("int", int):
            if isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()):
                raise ValueError
            return int(v)
        if t in ("float", float):
            return float(v)
        if t in ("bool", bool) and not isinstance(v, bool):
            if str(v).lower() in ("1", "true", "yes", "on"):
                return True
            if str(v).lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError
    except (TypeError, ValueError):
        raise CnnError(f"model config: {k} has a bad value {v!r}") from None
    return v


def build_model(cfg: ModelConfig):
    """The CNN for ``cfg`` as a ``torch.nn.Module`` mapping [N, C, H, W] float to [N, num_classes] logits."""
    import torch
    from torch import nn

    cfg.validate()
    layers: list[nn.Module] = []
    cin = cfg.channels
    for _ in range(cfg.depth):
        layers.append(nn.Conv2d(cin, cfg.filters, cfg.filter_size, bias=not cfg.batch_norm))
        if cfg.batch_norm:
            layers.append(nn.BatchNorm2d(cfg.filters))
        layers += [nn.ReLU(inplace=True), nn.MaxPool2d(cfg.pool_size)]
        cin = cfg.filters
    layers.append(nn.Flatten())
    layers.append(nn.Linear(cfg.flat_features(), cfg.dense, bias=not cfg.batch_norm))
    if cfg.batch_norm:
        layers.append(nn.BatchNorm1d(cfg.dense))
    layers.append(nn.ReLU(inplace=True))
    if cfg.dropout > 0:
        layers.append(nn.Dropout(cfg.dropout))
    layers.append(nn.Linear(cfg.dense, cfg.num_classes))
    model = nn.Sequential(*layers)
    for m in model.modules():
        if isinstance(m, nn.Conv2d | nn.Linear):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    # the output layer: small weights, so the first logits are near zero (loss ~ ln K at the start)
    out = layers[-1]
    with torch.no_grad():
        out.weight.mul_(0.1)
    return model


def describe(cfg: ModelConfig) -> str:
    """One line per layer with its output shape, for logs and the README."""
    lines = [f"input {cfg.channels}x{cfg.input_size}x{cfg.input_size}"]
    s = cfg.input_size
    for i in range(cfg.depth):
        s = s - cfg.filter_size + 1
        bn = " + BN" if cfg.batch_norm else ""
        lines.append(f"conv{i + 1} {cfg.filter_size}x{cfg.filter_size} x{cfg.filters}{bn} + ReLU -> "
                     f"{cfg.filters}x{s}x{s}")
        s //= cfg.pool_size
        lines.append(f"maxpool {cfg.pool_size}x{cfg.pool_size} -> {cfg.filters}x{s}x{s}")
    lines.append(f"flatten -> {cfg.flat_features()}")
    lines.append(f"dense {cfg.dense} + ReLU" + (f" + dropout {cfg.dropout}" if cfg.dropout else ""))
    lines.append(f"dense {cfg.num_classes} (logits; softmax + cross-entropy)")
    return "\n".join(lines)
