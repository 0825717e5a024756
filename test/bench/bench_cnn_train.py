"""Benchmark: CNN training throughput (images/s), our pipeline against a bare torch loop.

Two cases from issue 11 / thesis Tables 5.5-5.6, batch 16, ONE torch thread:
1. the baseline model at 32x32 (goal >= 1,000 img/s);
2. the modified model, 64x64 input with 64 filters (goal >= 100 img/s).

"ours" is ``rpa_cnn.train.train`` on the generated dataset: batches from the uint8 decode
cache, cv2 affine augmentation, normalisation, forward, backward and Adam step (decoding
and validation are outside the timed loop). The baseline, measured in the same run, is a
bare torch loop on pre-made random tensors with the same model and optimizer: the gap is
the cost of our data pipeline + augmentation. Prints a table and writes
bench_results/cnn_train.json. ``--quick`` runs fewer steps.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "cnn_train.json"
CASES = [("32x32, 32 filters (Table 5.5)", dict(input_size=32, filters=32), 1000.0),
         ("64x64, 64 filters (modified)", dict(input_size=64, filters=64), 100.0)]
BATCH = 16


def bare_loop(cfg, steps: int) -> float:
    """img/s of forward + backward + Adam on random tensors (no data pipeline)."""
    import torch
    import torch.nn.functional as F

    from rpa_cnn.model import build_model

    torch.manual_seed(0)
    m = build_model(cfg).train()
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    xs = [torch.randn(BATCH, 3, cfg.input_size, cfg.input_size) for _ in range(8)]
    ys = [torch.randint(0, 2, (BATCH,)) for _ in range(8)]
    for i in range(3):  # warm-up
        opt.zero_grad()
        F.cross_entropy(m(xs[i]), ys[i]).backward()
        opt.step()
    t0 = time.perf_counter()
    for i in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = F.cross_entropy(m(xs[i % 8]), ys[i % 8])
        loss.backward()
        opt.step()
        float(loss.detach())
    return steps * BATCH / (time.perf_counter() - t0)


def ours(cfg, split, steps: int, augment: bool = True) -> float:
    from rpa_cnn.train import TrainConfig, train

    res = train(cfg, TrainConfig(epochs=1, batch_size=BATCH, steps_per_epoch=steps, threads=1, augment=augment),
                split, progress=False, log=None)
    return res.images_per_s


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    from rpa_cnn.data import Augment, find_dataset, set_threads
    from rpa_cnn.model import ModelConfig
    from rpa_cnn.synthetic import make_dataset

    set_threads(1)
    steps = {32: 60 if quick else 300, 64: 15 if quick else 60}
    print(f"cnn_train benchmark ({'quick' if quick else 'full'}): batch {BATCH}, 1 torch thread, "
          f"{os.cpu_count()} CPUs", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ds = make_dataset(tmp, classes=("circle", "stripes"), per_class=200, size=80)
        split = find_dataset(ds)
        for name, kw, goal in CASES:
            cfg = ModelConfig(**kw)
            n = steps[cfg.input_size]
            split.arrays("train", cfg.input_size)
            split.arrays("val", cfg.input_size)  # decode outside the timing
            print(f"  {name}: {n} steps ...", flush=True)
            base = bare_loop(cfg, n)
            ours(cfg, split, max(5, n // 10))  # warm-up
            mine = ours(cfg, split, n)
            noaug = ours(cfg, split, n, augment=False)
            import numpy as np

            x, _ = split.arrays("train", cfg.input_size)
            rng = np.random.default_rng(0)
            aug = Augment()
            t0 = time.perf_counter()
            k = 0
            while time.perf_counter() - t0 < 0.5:
                aug(x[:BATCH], rng)
                k += 1
            aug_ips = k * BATCH / (time.perf_counter() - t0)
            rows.append({"case": name, "config": cfg.to_dict(), "steps": n, "ours_img_s": mine,
                         "ours_no_augment_img_s": noaug, "bare_torch_img_s": base, "augment_only_img_s": aug_ips,
                         "pipeline_overhead_pct": 100 * (base / mine - 1), "goal_img_s": goal,
                         "meets_goal": mine >= goal})
    print(f"\n{'case':32s} {'ours img/s':>11s} {'no aug':>9s} {'bare torch':>11s} {'overhead':>9s} "
          f"{'aug only':>10s} {'goal':>7s} result")
    print("-" * 104)
    for r in rows:
        print(f"{r['case']:32s} {r['ours_img_s']:11.0f} {r['ours_no_augment_img_s']:9.0f} "
              f"{r['bare_torch_img_s']:11.0f} {r['pipeline_overhead_pct']:8.1f}% {r['augment_only_img_s']:10.0f} "
              f"{r['goal_img_s']:7.0f} {'PASS' if r['meets_goal'] else 'MISS'}")
    import torch

    result = {"benchmark": "cnn_train", "quick": quick, "batch_size": BATCH, "threads": 1,
              "cpus": os.cpu_count(), "torch": torch.__version__, "cases": rows,
              "note": "bare_torch = same model + Adam on random tensors; overhead = our data pipeline + augmentation"}
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nwrote {OUT}")
    return 0 if all(r["meets_goal"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
