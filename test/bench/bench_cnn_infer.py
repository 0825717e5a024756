"""Benchmark: in-process classification latency per image, torch and ONNX Runtime, one thread.

For the baseline model at 32x32 (goal p95 <= 2 ms) and the modified 64x64 / 64-filter model
(goal p95 <= 10 ms), exported with ``rpa_cnn.export``, this times ``Classifier.classify`` on a
128x128 BGR image (crop -> resize INTER_AREA -> normalise -> run -> softmax -> top-k), for both
backends. The baseline, measured in the same run, is a raw ``onnxruntime`` ``session.run`` on an
already preprocessed tensor: the gap is our wrapper (preprocessing + softmax + top-k).
Prints a table and writes bench_results/cnn_infer.json. ``--quick`` runs fewer repeats.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "cnn_infer.json"
CASES = [("32x32, 32 filters", dict(input_size=32, filters=32), 2.0),
         ("64x64, 64 filters", dict(input_size=64, filters=64), 10.0)]


def _stats(samples: list[float]) -> dict:
    ms = np.sort(np.asarray(samples) * 1e3)
    return {"median_ms": float(np.median(ms)), "p95_ms": float(ms[min(len(ms) - 1, int(0.95 * len(ms)))]),
            "p99_ms": float(ms[min(len(ms) - 1, int(0.99 * len(ms)))]), "n": len(ms)}


def _time(fn, n: int) -> list[float]:
    for _ in range(min(50, n)):
        fn()
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    import torch

    from rpa_cnn.data import set_threads
    from rpa_cnn.export import export
    from rpa_cnn.infer import Classifier
    from rpa_cnn.model import ModelConfig, build_model

    set_threads(1)
    n = 300 if quick else 3000
    print(f"cnn_infer benchmark ({'quick' if quick else 'full'}): {n} calls each, 1 thread, {os.cpu_count()} CPUs",
          flush=True)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw, goal in CASES:
            cfg = ModelConfig(**kw)
            torch.manual_seed(0)
            model = build_model(cfg).eval()
            d = Path(tmp) / f"m{cfg.input_size}"
            export(model, ["a", "b"], cfg.to_dict(), d, normalisation={"mean": [0.5] * 3, "std": [0.25] * 3})
            ort_clf = Classifier.load(d / "model.onnx", backend="onnxruntime", threads=1)
            ts_clf = Classifier.load(d / "model.ts", backend="torch", threads=1)
            x = ort_clf.preprocess(image)[None]
            sess = ort_clf._run.session
            iname = sess.get_inputs()[0].name
            a = ort_clf.classify(image, top_k=2)
            b = ts_clf.classify(image, top_k=2)
            assert a[0][0] == b[0][0] and abs(a[0][2] - b[0][2]) < 1e-5, (a, b)
            print(f"  {name} ...", flush=True)
            raw = _time(lambda s=sess, i=iname, t=x: s.run(None, {i: t}), n)
            res = {"raw onnxruntime session.run (baseline)": _stats(raw),
                   "Classifier onnxruntime": _stats(_time(lambda c=ort_clf: c.classify(image), n)),
                   "Classifier torch (TorchScript)": _stats(_time(lambda c=ts_clf: c.classify(image), n))}
            for what, st in res.items():
                rows.append({"case": name, "what": what, **st, "goal_p95_ms": goal,
                             "meets_goal": st["p95_ms"] <= goal})
    print(f"\n{'case':20s} {'measurement':40s} {'median ms':>10s} {'p95 ms':>8s} {'p99 ms':>8s} "
          f"{'goal p95':>9s} result")
    print("-" * 108)
    for r in rows:
        print(f"{r['case']:20s} {r['what']:40s} {r['median_ms']:10.3f} {r['p95_ms']:8.3f} {r['p99_ms']:8.3f} "
              f"{r['goal_p95_ms']:9.1f} {'PASS' if r['meets_goal'] else 'MISS'}")
    import onnxruntime

    result = {"benchmark": "cnn_infer", "quick": quick, "image": [128, 128, 3], "threads": 1, "cpus": os.cpu_count(),
              "torch": torch.__version__, "onnxruntime": onnxruntime.__version__, "rows": rows}
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nwrote {OUT}")
    ours = [r for r in rows if r["what"].startswith("Classifier")]
    return 0 if all(r["meets_goal"] for r in ours) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
