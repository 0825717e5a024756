"""Soak: the full chain (camera -> vps_node -> bridge -> sim_autopilot, recorder, monitor) for
30 minutes at 30 Hz. Does any process grow, and does the pose stream ever stall?

Each node runs in its own process exactly as ``./rpa sim`` starts it (the same plan). Every
``--sample-s`` seconds this script reads each process's resident set size (VmRSS) from
/proc. Growth is judged per process as the median RSS over the last 10 % of the run against
the median over the 10 % after the warm-up (the first ``--warmup-min`` minutes, or 10 % of a
short run): goal <= 5 %. Pose gaps come from the recorded bag (``vps/vehicle/pose`` header
stamps, and the recorder's receive times) and from what the autopilot stand-in received
(VISION_POSITION_ESTIMATE gaps): goal no gap over 300 ms, ArduPilot's external-nav timeout.

There is no competing tool to run beside it: the reference is each process's own RSS after
its warm-up, measured in the same run. Not run in CI (30 min). ``--quick``: 3 minutes.
Prints a table, writes bench_results/soak.json and bench_results/soak_rss.png.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "soak.json"
PNG = ROOT / "bench_results" / "soak_rss.png"
GROWTH_GOAL_PCT = 5.0
GAP_GOAL_S = 0.3


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def window_median(samples: list[tuple[float, int]], t0: float, t1: float) -> float:
    xs = [v for t, v in samples if t0 <= t <= t1]
    return float(statistics.median(xs)) if xs else float("nan")


def late_slope_mib_per_h(samples: list[tuple[float, int]]) -> float:
    """Least-squares slope of RSS over the second half of the run (MiB per hour): a leak keeps a
    slope; a step (memory kept after a load spike) does not."""
    half = [(t, v) for t, v in samples if t >= samples[-1][0] / 2]
    if len(half) < 3:
        return float("nan")
    ts = [t for t, _ in half]
    vs = [v / 1024 for _, v in half]
    mt, mv = statistics.fmean(ts), statistics.fmean(vs)
    den = sum((t - mt) ** 2 for t in ts)
    return 3600.0 * sum((t - mt) * (v - mv) for t, v in zip(ts, vs, strict=True)) / den if den else float("nan")


def max_gap(xs: list[float]) -> float:
    xs = sorted(xs)
    return max((b - a for a, b in itertools.pairwise(xs)), default=float("nan"))


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--quick", action="store_true", help="3 minutes")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--warmup-min", type=float, default=2.0)
    p.add_argument("--sample-s", type=float, default=5.0)
    return p.parse_args(argv)


def run_chain(specs: list, minutes: float, sample_s: float) -> tuple[dict[str, list[tuple[float, int]]], list, dict,
                                                                     float]:
    """Start the chain as ``./rpa sim`` does and sample each process's RSS every ``sample_s`` until
    the flight ends or a process fails: (samples per process, (name, code) of those that died,
    exit codes, seconds run). Prints the end of the log of each process that failed."""
    from rpa_sim import sim_flight
    from rpa_vision_bringup.runner import Runner

    duration_s = minutes * 60.0
    samples: dict[str, list[tuple[float, int]]] = {s.name: [] for s in specs}
    t_start = time.monotonic()
    with Runner(quiet=tuple(s.name for s in specs)) as run:
        for spec in specs:
            if spec.name == "camera":
                sim_flight._wait_until_ready(run)
            run.start(spec)
            time.sleep(0.3)
        t_start = time.monotonic()
        next_report = t_start + 60.0
        deadline = t_start + duration_s + sim_flight.STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            if run.failed():
                break
            now = time.monotonic() - t_start
            for spec, proc in run.procs:
                v = rss_kib(proc.pid)
                if v is not None:
                    samples[spec.name].append((now, v))
            if time.monotonic() >= next_report:
                cur = ", ".join(f"{n} {s[-1][1] / 1024:.0f}" for n, s in samples.items() if s)
                print(f"soak: {now / 60:5.1f}/{minutes:g} min, RSS MiB: {cur}", flush=True)
                next_report += 60.0
            time.sleep(sample_s)
        died = run.failed()
        codes = run.stop()
    died = [(n, c) for n, c in died if not (n == "flight_monitor" and c == 0)]
    elapsed = time.monotonic() - t_start
    for name, code in codes.items():
        if code not in (0, -2) or name in dict(died):
            tail = "\n".join(f"  [{name}] {x}" for x in run.captured.get(name, [])[-sim_flight.LOG_TAIL_LINES:])
            print(f"soak: {name} exited with code {code}; the end of its log:\n{tail}", flush=True)
    return samples, died, codes, elapsed


def rss_rows(samples: dict[str, list[tuple[float, int]]], warmup_s: float, duration_s: float) -> list[dict]:
    """Per process: RSS after the warm-up and at the end (medians of 10 % windows), growth, slope."""
    rows = []
    for name, s in samples.items():
        if not s:
            continue
        end = s[-1][0]
        early = window_median(s, warmup_s, warmup_s + 0.1 * duration_s)
        late = window_median(s, end - 0.1 * duration_s, end)
        growth = 100.0 * (late - early) / early if early > 0 else float("nan")
        rows.append({"process": name, "rss_after_warmup_mib": early / 1024, "rss_end_mib": late / 1024,
                     "growth_pct": growth, "max_mib": max(v for _, v in s) / 1024, "samples": len(s),
                     "late_slope_mib_per_h": late_slope_mib_per_h(s)})
    return rows


def pose_gaps(work: Path) -> dict:
    """Pose stream gaps from the recorded bag and from what the autopilot stand-in received."""
    from rpa_common.stamps import header_stamp_s

    from rpa_vision_bringup.recording import read_bag

    stamps, rx = [], []
    for m in read_bag(work / "bag", ["/vps/vehicle/pose"]):
        stamps.append(header_stamp_s(m.msg))
        rx.append(m.timestamp_ns * 1e-9)
    ap_path = work / "autopilot.json"
    ap = json.loads(ap_path.read_text()) if ap_path.exists() else {}
    return {"poses": len(stamps), "max_gap_stamp_s": max_gap(stamps), "max_gap_received_s": max_gap(rx),
            "autopilot_estimates": ap.get("vision_position_estimates", 0),
            "autopilot_max_gap_s": ap.get("max_gap_s", float("nan")),
            "autopilot_gaps_over_300ms": ap.get("gaps_over_300ms")}


def print_report(rows: list[dict], gaps: dict) -> None:
    print(f"{'process':16} {'RSS after warm-up':>18} {'RSS at the end':>15} {'growth':>8} {'max':>8} "
          f"{'2nd-half slope':>15}")
    for r in rows:
        ok = "ok" if r["growth_pct"] <= GROWTH_GOAL_PCT else "OVER"
        print(f"{r['process']:16} {r['rss_after_warmup_mib']:15.1f} MiB {r['rss_end_mib']:12.1f} MiB "
              f"{r['growth_pct']:7.2f}% {r['max_mib']:6.1f} MiB {r['late_slope_mib_per_h']:8.2f} MiB/h  "
              f"{ok} (goal <= {GROWTH_GOAL_PCT:g} %)")
    print(f"poses recorded {gaps['poses']}, max gap by stamp {gaps['max_gap_stamp_s'] * 1e3:.0f} ms, by receive "
          f"time {gaps['max_gap_received_s'] * 1e3:.0f} ms; autopilot got {gaps['autopilot_estimates']} estimates, "
          f"max gap {gaps['autopilot_max_gap_s'] * 1e3:.0f} ms, gaps over 300 ms "
          f"{gaps['autopilot_gaps_over_300ms']} (goal: none over {GAP_GOAL_S * 1e3:.0f} ms)")


def plot_rss(samples: dict[str, list[tuple[float, int]]], warmup_s: float, fps: float) -> bool:
    """soak_rss.png; False when matplotlib is missing."""
    try:
        import matplotlib
    except ImportError:
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, s in samples.items():
        if s:
            ax.plot([t / 60 for t, _ in s], [v / 1024 for _, v in s], label=name)
    ax.axvline(warmup_s / 60, color="grey", ls=":", label="end of warm-up")
    ax.set_xlabel("minutes")
    ax.set_ylabel("RSS (MiB)")
    ax.set_title(f"soak: full chain at {fps:g} fps")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(PNG, dpi=100)
    return True


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    minutes = 3.0 if args.quick else args.minutes
    duration_s = minutes * 60.0
    warmup_s = min(args.warmup_min * 60.0, 0.1 * duration_s)

    from rpa_sim import sim_flight

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(150, 230)))
    work = Path(tempfile.mkdtemp(prefix="rpa_soak_"))
    flight = sim_flight.build_parser().parse_args(["--duration", str(duration_s), "--fps", str(args.fps)])
    specs = sim_flight.plan(flight, work)
    print(f"soak: full chain for {minutes:g} min at {args.fps:g} fps, sampling RSS every {args.sample_s:g} s; "
          f"work dir {work}", flush=True)
    samples, died, codes, elapsed = run_chain(specs, minutes, args.sample_s)
    rows = rss_rows(samples, warmup_s, duration_s)
    gaps = pose_gaps(work)
    print(f"\nsoak: ran {elapsed / 60:.1f} min (goal {minutes:g}); warm-up {warmup_s:.0f} s; "
          f"processes that died: {died or 'none'}; exit codes {codes}")
    print_report(rows, gaps)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"minutes": minutes, "elapsed_min": elapsed / 60, "fps": args.fps,
                               "died": died, "exit_codes": codes, "rss": rows, "gaps": gaps,
                               "samples": samples}, indent=1))
    print(f"wrote {OUT} and {PNG}" if plot_rss(samples, warmup_s, args.fps) else f"wrote {OUT}")
    over = [r for r in rows if not r["growth_pct"] <= GROWTH_GOAL_PCT]
    stalled = not (gaps["max_gap_stamp_s"] <= GAP_GOAL_S)
    return 1 if died or over or stalled else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
