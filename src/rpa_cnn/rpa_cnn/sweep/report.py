"""The sweep's tables and files: the printed/markdown tables and effects/datasize JSON, CSV and MD."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rpa_cnn.sweep.plots import plot_curves, plot_data_size

EFFECT_RULE = ("paired same-seed differences d = final(variant) - final(baseline), two-sided paired t-test: "
               "positive / negative when p < 0.05, else within noise; fewer than 3 pairs: not enough repeats; "
               "s/run is timed after the images are decoded and torch is warmed up (decode_seconds, "
               "warmup_seconds, once)")

if TYPE_CHECKING:
    from rpa_cnn.sweep.config import SweepConfig
    from rpa_cnn.sweep.run import SweepResult

def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{100 * x:.1f}"


def _diff_text(r: dict[str, Any]) -> str:
    """The paired difference: mean, its 95 % interval and the test's p (or the number of pairs)."""
    d = f"{100 * r['diff']:+.1f}"
    if r.get("pairs", 0) < 3 or math.isnan(r.get("p_value", float("nan"))):
        return f"{d} ({r.get('pairs', 0)} pair(s))"
    lo, hi = r["ci95"]
    return f"{d} [{100 * lo:+.1f}, {100 * hi:+.1f}], p {r['p_value']:.2g}"


def format_table(rows: Sequence[dict[str, Any]], markdown: bool = False) -> str:
    sym = "std" if rows and rows[0]["spread_mode"] == "std" else "half range"
    head = ["variant", "change", "n", f"final val acc % (mean ± {sym})", "min-max %", "diff vs baseline (pp)",
            "effect", "Table 5.7", "s/run"]
    body = []
    for r in rows:
        eff = r["effect"] + (f" ({r['note']})" if r.get("note") else "")
        body.append([r["variant"], r["change"] or "-", str(r["n"]), f"{_pct(r['mean'])} ± {_pct(r['spread'])}",
                     f"{_pct(r['min'])}-{_pct(r['max'])}",
                     "-" if r["variant"] == "baseline" else _diff_text(r),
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
           "effect_rule": EFFECT_RULE, "spread": cfg.spread,
           "repeats": cfg.repeats, "seeds": [cfg.seed + r for r in range(cfg.repeats)], "baseline": cfg.baseline,
           "dataset": _split_info(split), "table": res.rows, "runs": [r.to_dict() for r in res.runs],
           "seconds": res.seconds}
    if res.decode_seconds is not None:
        doc["decode_seconds"] = res.decode_seconds
    if res.warmup_seconds is not None:
        doc["warmup_seconds"] = res.warmup_seconds
    paths["json"].write_text(json.dumps(doc, indent=1, default=str))
    _write_csv(paths["csv"], res.rows)
    paths["md"].write_text(f"Final validation accuracy over {cfg.repeats} repeat(s); spread = {cfg.spread}. "
                           f"Effect: {EFFECT_RULE}.\n\n" + format_table(res.rows, markdown=True) + "\n")
    plot_curves(res.runs, [r["variant"] for r in res.rows], paths["png"], cfg.spread)
    return {k: str(v) for k, v in paths.items()}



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
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "datasize.json", "csv": out / "datasize.csv", "md": out / "datasize.md",
             "png": out / "datasize.png"}
    doc = {"what": "final validation accuracy against training images per class (validation set fixed)",
           "knobs": knobs, "repeats": cfg.repeats, "dataset": _split_info(split),
           "available_per_class": res["available_per_class"], "dropped_sizes": res["dropped_sizes"],
           "table": res["rows"], "runs": [r.to_dict() for r in res["runs"]], "seconds": res["seconds"],
           "decode_seconds": res.get("decode_seconds"), "warmup_seconds": res.get("warmup_seconds")}
    paths["json"].write_text(json.dumps(doc, indent=1, default=str))
    _write_csv(paths["csv"], res["rows"])
    paths["md"].write_text(format_data_size(res["rows"], markdown=True) + "\n")
    plot_data_size(res["rows"], res["runs"], paths["png"], cfg.repeats, cfg.spread)
    return {k: str(v) for k, v in paths.items()}


