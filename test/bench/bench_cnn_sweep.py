"""Benchmark: the parameter sweep on the generated set (with its Table 5.7), and transfer feature extraction.

Measures, in one run on this machine, ONE torch thread:

1. ``sweep.run_sweep`` (baseline + the Table 5.6 variants x repeats, every run's history, plot
   and checkpoint written, the effects table, curves.png) on a generated 4-class set; the
   table is printed with the seconds per training run. Baseline in the same run: the SAME
   trainings (same configs, seeds, split) as a plain loop of ``train.train`` calls, no out_dir,
   no sweep machinery, run before AND after the sweep (the faster pass is the baseline: the
   machine's load drifts). The difference is the sweep's overhead; the final accuracies must
   be identical (same seeds, one thread).
2. transfer feature extraction per image at 224 px (``transfer.extract``: uint8 BGR ->
   normalised tensor -> EfficientNet-Lite0 -> pooled 1280-d features), against a plain torch
   forward (``extract_features`` + average pool) of the package's own model on a pre-made tensor.

Prints tables and writes bench_results/cnn_sweep.json. ``--quick``: fewer images, epochs, variants.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "cnn_sweep.json"


def bench_sweep(quick: bool, tmp: Path) -> dict:
    from rpa_cnn import sweep
    from rpa_cnn.data import find_dataset
    from rpa_cnn.synthetic import make_dataset
    from rpa_cnn.train import train

    per_class, epochs, repeats = (40, 2, 2) if quick else (120, 4, 3)
    data = make_dataset(tmp / "data", classes=("circle", "square", "stripes", "checker"), per_class=per_class,
                        size=64, seed=11)
    cfg = sweep.parse_config({"repeats": repeats, "baseline": {"epochs": epochs}})
    if quick:
        cfg.variants = [v for v in cfg.variants if v.name in ("filters_64", "pool_4x4")]
    names = ["baseline"] + [v.name for v in cfg.variants]
    plan = [("baseline", dict(cfg.baseline))] + [(v.name, dict(cfg.baseline, **v.overrides)) for v in cfg.variants]
    seeds = [cfg.seed + r for r in range(cfg.repeats)]
    print(f"  sweep: {len(names)} configurations x {repeats} repeats, {epochs} epochs, "
          f"{per_class} images/class x 4 classes", flush=True)

    def plain_loop() -> tuple[float, dict, dict]:
        split = find_dataset(data, seed=0)   # a fresh split: it pays the decoding, as the sweep does
        finals: dict[tuple[str, int], float] = {}
        secs: dict[str, list[float]] = {n: [] for n in names}
        t0 = time.perf_counter()
        for name, knobs in plan:
            for s in seeds:
                mcfg, tcfg = sweep.split_knobs(dict(knobs, seed=s, threads=1), len(split.classes))
                t1 = time.perf_counter()
                res = train(mcfg, tcfg, split, out_dir=None, progress=False, log=None)
                secs[name].append(time.perf_counter() - t1)
                finals[(name, s)] = res.history[-1].val_acc
        return time.perf_counter() - t0, finals, secs

    # plain, sweep, plain again (A-B-A): the machine's load drifts; the faster plain pass is the baseline
    plain_a, plain_final, plain_secs = plain_loop()
    print(f"  plain loop of train.train: {plain_a:.1f} s", flush=True)
    split2 = find_dataset(data, seed=0)
    t0 = time.perf_counter()
    res = sweep.run_sweep(cfg, split2, tmp / "sweep", progress=False, overrides={"threads": 1})
    sweep_total = time.perf_counter() - t0
    print(f"  sweep.run_sweep: {sweep_total:.1f} s", flush=True)
    plain_b, final_b, secs_b = plain_loop()
    print(f"  plain loop again: {plain_b:.1f} s", flush=True)
    if plain_b < plain_a:
        plain_secs = secs_b
    plain_total = min(plain_a, plain_b)
    split = split2
    identical = all(abs(r.final - plain_final[(r.config, r.seed)]) < 1e-12 for r in res.runs) and final_b == plain_final
    print("\n" + sweep.format_table(res.rows) + "\n")
    per_run = [{"variant": n, "sweep_s_per_run": statistics.fmean([r.seconds for r in res.runs if r.config == n]),
                "plain_s_per_run": statistics.fmean(plain_secs[n])} for n in names]
    return {"configurations": names, "repeats": repeats, "epochs": epochs, "images_per_class": per_class,
            "classes": 4, "n_train": len(split.train), "n_val": len(split.val), "table": res.rows,
            "per_run": per_run, "sweep_total_s": sweep_total, "plain_loop_total_s": plain_total,
            "overhead_pct": 100 * (sweep_total / plain_total - 1), "identical_finals": identical}


def bench_features(quick: bool) -> dict:
    import numpy as np
    import torch
    from efficientnet_lite_pytorch import EfficientNet

    from rpa_cnn import transfer

    torch.set_num_threads(1)
    size = 224
    n, batch = (16, 16) if quick else (64, 32)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(n)]
    weights = transfer.load_weights()
    net = transfer.TransferNet(2, size, weights=weights).eval()
    plain = EfficientNet.from_name("efficientnet-lite0", image_size=size)
    plain.load_state_dict(weights, strict=True)
    plain.eval()
    pool = torch.nn.AdaptiveAvgPool2d(1)
    x = transfer.to_tensor(images[:batch]).flip(1).contiguous()  # RGB, as the package expects

    def ours() -> float:
        t = time.perf_counter()
        transfer.extract(net, images, batch_size=batch)
        return (time.perf_counter() - t) / n

    def bare() -> float:
        t = time.perf_counter()
        with torch.no_grad():
            for i in range(0, n, batch):
                torch.flatten(pool(plain.extract_features(x[: min(batch, n - i)])), 1)
        return (time.perf_counter() - t) / n

    ours(), bare()  # warm-up
    o, b = [], []
    for _ in range(3 if quick else 4):  # interleaved, best of each: the machine's load drifts
        o.append(ours())
        b.append(bare())
    # the same features? (ours flips BGR -> RGB inside; the package gets RGB)
    with torch.no_grad():
        f_ours = transfer.extract(net, images[:4])
        f_bare = torch.flatten(pool(plain.extract_features(x[:4])), 1)
    return {"input_px": size, "images": n, "batch": batch, "threads": 1,
            "ours_ms_per_image": 1e3 * min(o), "plain_torch_ms_per_image": 1e3 * min(b),
            "overhead_pct": 100 * (min(o) / min(b) - 1), "max_feature_diff": float((f_ours - f_bare).abs().max())}


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    import torch

    torch.set_num_threads(1)
    print(f"cnn_sweep benchmark ({'quick' if quick else 'full'}): 1 torch thread, {os.cpu_count()} CPUs", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        sw = bench_sweep(quick, Path(tmp))
    print(f"{'configuration':14s} {'sweep s/run':>12s} {'plain s/run':>12s}")
    for r in sw["per_run"]:
        print(f"{r['variant']:14s} {r['sweep_s_per_run']:12.2f} {r['plain_s_per_run']:12.2f}")
    print(f"total: sweep {sw['sweep_total_s']:.1f} s, plain loop {sw['plain_loop_total_s']:.1f} s, overhead "
          f"{sw['overhead_pct']:+.1f} %; identical final accuracies: {sw['identical_finals']}\n", flush=True)
    ft = bench_features(quick)
    print(f"{'feature extraction, 224 px, 1 thread':40s} {'ms/image':>9s}")
    print(f"{'ours (transfer.extract, uint8 BGR in)':40s} {ft['ours_ms_per_image']:9.1f}")
    print(f"{'plain torch forward (package model)':40s} {ft['plain_torch_ms_per_image']:9.1f}")
    print(f"overhead {ft['overhead_pct']:+.1f} %, max feature difference {ft['max_feature_diff']:.2e}")
    result = {"benchmark": "cnn_sweep", "quick": quick, "cpus": os.cpu_count(), "torch": torch.__version__,
              "sweep": sw, "features": ft,
              "note": "plain loop = the same train.train calls (configs, seeds, split) without the sweep machinery "
                      "or per-run files; features baseline = the package's EfficientNet.extract_features + pool on "
                      "a pre-made RGB tensor"}
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1, default=str) + "\n")
    print(f"\nwrote {OUT}")
    return 0 if sw["identical_finals"] and ft["max_feature_diff"] < 1e-3 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
