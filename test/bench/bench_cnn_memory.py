"""Benchmark: CPU per image of ``train``, ``train --backbone`` and ``n50`` with and without
rpa_common.memory.keep_large_buffers() (issue 24 item 3), A/B in one run.

Each measurement is a fresh process (``RPA_KEEP_LARGE_BUFFERS=0``: glibc's malloc defaults, the
"before"; ``1``: the CLIs' default since issue 24) that imports the package first and then times
the console script's ``main()`` alone with ``getrusage``: user + system CPU and minor page faults,
divided by the images it processed. The runs alternate before/after, ``--repeats`` times each,
on a generated set. Prints a table with medians and the after/before ratio and writes
bench_results/cnn_memory.json. ``--quick``: fewer images and 2 repeats.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "cnn_memory.json"

CHILD = r"""
import json, resource, sys
import torch, cv2, onnxruntime  # imports outside the timed part
from rpa_cnn import cli, n50_cli, transfer
which, argv = sys.argv[1], json.loads(sys.argv[2])
main = n50_cli.main if which == "n50" else cli.main
r0 = resource.getrusage(resource.RUSAGE_SELF)
rc = main(argv)
r1 = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"rc": rc, "user": r1.ru_utime - r0.ru_utime, "sys": r1.ru_stime - r0.ru_stime,
                  "minflt": r1.ru_minflt - r0.ru_minflt}))
"""


def child(which: str, argv: list[str], keep: bool) -> dict:
    env = {**os.environ, "RPA_KEEP_LARGE_BUFFERS": "1" if keep else "0", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD, which, json.dumps(argv)], env=env, capture_output=True,
                         text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"bench_cnn_memory: {which} failed:\n{out.stderr[-2000:]}")
    d = json.loads(out.stdout.strip().splitlines()[-1])
    if d["rc"] != 0:
        raise SystemExit(f"bench_cnn_memory: {which} exited {d['rc']}:\n{out.stderr[-2000:]}")
    return d


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    repeats = 2 if quick else 3
    per_class = 20 if quick else 60
    with tempfile.TemporaryDirectory() as tmp:
        from rpa_cnn.synthetic import make_dataset

        data = Path(tmp) / "data"
        make_dataset(data, classes=("circle", "stripes"), per_class=per_class, size=224, seed=1)
        n_img = 2 * per_class
        first = Path(tmp) / "model"
        cases = {
            "train --backbone (224 px features)": ("train", [str(data), "--backbone", "efficientnet_lite0",
                                                             "--epochs", "2", "--no-progress", "--no-export",
                                                             "--out", str(Path(tmp) / "t")], n_img),
            "train (thesis CNN, 64 px, 2 epochs)": ("train", [str(data), "--input-size", "64", "--epochs", "2",
                                                             "--no-progress", "--no-export",
                                                             "--out", str(Path(tmp) / "c")], 2 * n_img),
        }
        # a model for n50: the thesis CNN at 64 px, exported once (not timed)
        child("train", [str(data), "--input-size", "64", "--epochs", "1", "--no-progress", "--out", str(first)], True)
        cases["n50 (64 px model, 8 grid points)"] = ("n50", [str(first / "model.onnx"), str(data), "--name", "bench",
                                                            "--critical-px", "224", "--n-points", "8",
                                                            "--bootstrap", "20", "--min-fit-p", "0",
                                                            "--no-progress", "--out", str(Path(tmp) / "n")],
                                                    n_img * 8)
        rows = []
        for label, (which, args, images) in cases.items():
            runs: dict[str, list[dict]] = {"before": [], "after": []}
            for _ in range(repeats):
                for mode in ("before", "after"):
                    runs[mode].append(child(which, args, mode == "after"))
            med = {m: {"cpu_ms": statistics.median(1e3 * (r["user"] + r["sys"]) / images for r in rs),
                       "sys_ms": statistics.median(1e3 * r["sys"] / images for r in rs),
                       "minflt": statistics.median(r["minflt"] / images for r in rs)} for m, rs in runs.items()}
            rows.append({"case": label, "images": images, "repeats": repeats, "before": med["before"],
                         "after": med["after"], "ratio_cpu": med["after"]["cpu_ms"] / med["before"]["cpu_ms"],
                         "ratio_minflt": med["after"]["minflt"] / max(med["before"]["minflt"], 1e-9), "runs": runs})
    head = f"{'case':38} {'CPU ms/img before':>17} {'after':>8} {'ratio':>6} {'sys ms/img b/a':>15} " \
           f"{'faults/img before':>17} {'after':>8}"
    print(head)
    print("-" * len(head))
    for r in rows:
        b, a = r["before"], r["after"]
        print(f"{r['case']:38} {b['cpu_ms']:17.2f} {a['cpu_ms']:8.2f} {r['ratio_cpu']:6.2f} "
              f"{b['sys_ms']:7.2f}/{a['sys_ms']:<7.2f} {b['minflt']:17.0f} {a['minflt']:8.0f}")
    print(f"medians of {repeats} alternating runs each; before = RPA_KEEP_LARGE_BUFFERS=0 (glibc defaults)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"quick": quick, "rows": rows}, indent=1) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
