"""The SITL scenarios, each flown on the VPS chain and on SITL's own ideal vision: ``./rpa bench sitl``.

Every scenario of ``./rpa sim --autopilot sitl`` (hover 60 s, land from 3 m and 0.5 m off, camera loss,
the 1 m/s square) is flown ``--runs`` times (default 3) on the production chain (sim camera 640x480 @ 30
fps -> camera_node -> vps_node -> bridge_node -> ArduCopter SITL's EKF3), and ``--baseline-runs`` times
(default 1) on the baseline: the same ArduCopter flying on SITL's built-in simulated motion capture
(``--serial5=sim:vicon:``, ArduPilot's VisionPosition autotest), the ideal external navigation a user
could have instead of a camera. All figures come from SITL's truth (``SIM_STATE``). Medians over the
runs; the load average during each run is kept beside it. Real time: about 25 minutes in all.

Prints a table, writes ``bench_results/sitl.json``. ``--quick``: one run each of hover (20 s) and land,
no baseline. ``--scenarios hover,land`` picks some.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "sitl.json"
SCENARIOS = ("hover", "land", "camera_loss", "fast")
# (label, figure path, unit scale, unit) per scenario: what the table shows
FIGURES = {
    "hover": [("horizontal error p95", ("horizontal_error_p95_m",), 100, "cm"),
              ("horizontal error max", ("horizontal_error_max_m",), 100, "cm"),
              ("EKF vs truth p95", ("ekf_vs_truth", "horizontal_p95_m"), 100, "cm"),
              ("EKF pos test ratio p95", ("ekf", "pos_horiz_variance", "p95"), 1, "")],
    "land": [("touchdown offset", ("landing", "touchdown_offset_m"), 100, "cm"),
             ("descent time", ("landing", "descent_s"), 1, "s")],
    "camera_loss": [("drift max", ("drift_max_m",), 100, "cm"),
                    ("EKF flags lost for", ("ekf_flags_lost_for_s",), 1, "s"),
                    ("EKF back after uncover", ("ekf_recovered_after_uncover_s",), 1, "s")],
    "fast": [("cross-track p95", ("cross_track_p95_m",), 100, "cm"),
             ("cross-track max", ("cross_track_max_m",), 100, "cm"),
             ("mean speed", ("mean_speed_mps",), 1, "m/s")],
}


def _get(d: dict, path: tuple) -> float:
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return float("nan")
        d = d[k]
    return float(d) if isinstance(d, int | float) else float("nan")


def fly(scenario: str, vision: str, hold: float | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_sitl_") as tmp:
        summary = Path(tmp) / "s.json"
        cmd = [sys.executable, "-m", "rpa_sim.sim_flight", "--autopilot", "sitl", "--scenario", scenario,
               "--vision", vision, "--summary", str(summary)]
        if hold is not None:
            cmd += ["--hold", str(hold)]
        t0 = time.monotonic()
        load0 = os.getloadavg()[0]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        res = {"scenario": scenario, "vision": vision, "exit": p.returncode, "wall_s": time.monotonic() - t0,
               "load_start": load0, "load_end": os.getloadavg()[0]}
        if summary.exists():
            s = json.loads(summary.read_text())
            res["figures"] = s.get("figures", {})
            res["verdict"] = s.get("verdict", [])
        else:
            res["error"] = (p.stderr or p.stdout).strip().splitlines()[-3:]
        return res


def table(runs: list[dict]) -> str:
    rows = [f"{'scenario':<12} {'figure':<24} {'VPS chain (median [runs])':<36} {'SITL vicon (ideal)':<20} {'load':>9}"]
    for sc in SCENARIOS:
        ours = [r for r in runs if r["scenario"] == sc and r["vision"] == "camera"]
        base = [r for r in runs if r["scenario"] == sc and r["vision"] == "vicon"]
        if not ours and not base:
            continue
        for label, path, scale, unit in FIGURES[sc]:
            def cell(rs: list[dict], path: tuple = path, scale: float = scale, unit: str = unit) -> str:
                v = [_get(r.get("figures", {}), path) * scale for r in rs]
                v = [x for x in v if not math.isnan(x)]
                if not v:
                    return "-"
                return f"{statistics.median(v):.2f} {unit} [{', '.join(f'{x:.2f}' for x in v)}]"
            load = "/".join(f"{r['load_start']:.1f}" for r in ours) or "-"
            rows.append(f"{sc:<12} {label:<24} {cell(ours):<36} {cell(base):<20} {load:>9}")
        passed = sum(1 for r in ours if r.get("verdict") and all(c["passed"] for c in r["verdict"]))
        rows.append(f"{sc:<12} {'verdict PASS':<24} {f'{passed}/{len(ours)}':<36}")
    return "\n".join(rows)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline-runs", type=int, default=1)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    a = ap.parse_args(argv)
    scenarios = [s for s in a.scenarios.split(",") if s]
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad:
        print(f"bench_sitl: error: unknown scenario(s) {', '.join(bad)} (have {', '.join(SCENARIOS)})", file=sys.stderr)
        return 2
    hold = None
    if a.quick:
        scenarios, a.runs, a.baseline_runs, hold = ["hover", "land"], 1, 0, 20.0
    try:
        from rpa_sim.sitl.runner import find_binary

        find_binary()
    except Exception as exc:  # no SITL: say so and skip
        print(f"bench_sitl: skipped: {exc}")
        return 0
    runs = []
    plan = [(sc, "camera") for sc in scenarios for _ in range(a.runs)]
    plan += [(sc, "vicon") for sc in scenarios for _ in range(a.baseline_runs)]
    for i, (sc, vision) in enumerate(plan, 1):
        print(f"[{i}/{len(plan)}] {sc} on {vision} ...", flush=True)
        r = fly(sc, vision, hold if sc == "hover" else None)
        ok = r.get("verdict") and all(c["passed"] for c in r["verdict"])
        print(f"    exit {r['exit']} in {r['wall_s']:.0f} s, {'PASS' if ok else 'FAIL'}, load {r['load_start']:.1f}"
              + (f": {r.get('error')}" if "error" in r else ""), flush=True)
        runs.append(r)
    print()
    print(table(runs))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"runs": runs, "cpu_count": os.cpu_count(), "quick": a.quick}, indent=1, default=str))
    print(f"\nwrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
