"""The sweep's plots: Fig. 5.9's curves per variant, and accuracy against images per class."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rpa_cnn.sweep.stats import mean_curve

if TYPE_CHECKING:
    from rpa_cnn.sweep.run import RunRecord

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


def plot_data_size(rows: Sequence[dict[str, Any]], runs: Sequence[RunRecord], path: Path, repeats: int,
                   mode: str = "std") -> None:
    """Final validation accuracy against training images per class: mean, band and every run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    x = [r["per_class"] for r in rows]
    m = [100 * r["mean"] for r in rows]
    if mode == "minmax":
        lo, hi = [100 * r["min"] for r in rows], [100 * r["max"] for r in rows]
    else:
        lo = [100 * (r["mean"] - r["spread"]) for r in rows]
        hi = [100 * (r["mean"] + r["spread"]) for r in rows]
    ax.plot(x, m, marker="o")
    ax.fill_between(x, [max(0.0, v) for v in lo], [min(100.0, v) for v in hi], alpha=0.25)
    for r in runs:
        ax.scatter(int(r.config[1:]), 100 * r.final, s=8, color="k", alpha=0.4)
    if len(x) > 1:
        from matplotlib.ticker import NullLocator

        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xticks(x)
    ax.set_xticklabels([str(v) for v in x])
    ax.set_xlabel("training images per class")
    ax.set_ylabel("final validation accuracy %")
    ax.set_title(f"{repeats} run(s) per size, band {'min-max' if mode == 'minmax' else '±1 std'}",
                 fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
