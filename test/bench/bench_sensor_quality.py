"""Benchmark: the sensor-quality envelope (200 x 200 grid x 3 tasks), computed and served.

Measures, in one run on this machine:
1. library compute time of the envelope (numpy), against a naive per-point pure-Python loop
   of the same equations (the baseline; its answer is checked to agree);
2. filling + serialising the 200 x 200 x 3 response: array.array buffers (what the node does)
   against plain Python lists (the naive way);
3. the service round trip of /sensor_quality/envelope through a real rclpy graph (node in a
   subprocess, client in this process), and of the small /sensor_quality/point for reference.

Targets (issue 3): compute <= 20 ms, envelope round trip <= 50 ms.
Prints a table and writes bench_results/sensor_quality.json. ``--quick`` does fewer repeats.
"""

from __future__ import annotations

import array
import json
import math
import os
import random
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "sensor_quality.json"
N_ALT = N_GR = 200
TARGET_COMPUTE_MS = 20.0
TARGET_ROUND_TRIP_MS = 50.0


def _stats(samples_s: list[float]) -> dict:
    ms = sorted(s * 1e3 for s in samples_s)
    return {"median_ms": statistics.median(ms), "p90_ms": ms[min(len(ms) - 1, int(0.9 * len(ms)))],
            "min_ms": ms[0], "n": len(ms)}


def _time(fn, repeats: int) -> tuple[list[float], object]:
    out = None
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        samples.append(time.perf_counter() - t0)
    return samples, out


def naive_envelope(cam, dc: float, n50s: list[float], alt: list[float], gr: list[float]) -> list:
    """The same equations, one grid point and one task at a time, in plain Python."""
    hfov = math.radians(cam.hfov_deg)
    vfov = 2.0 * math.atan(math.tan(hfov / 2.0) / (cam.width_px / cam.height_px))
    out = []
    for n50 in n50s:
        grid = []
        for h in alt:
            row = []
            for g in gr:
                r = math.sqrt(h * h + g * g)
                theta = math.atan2(g, h)
                gsd_h = 2.0 * math.tan(hfov / (2.0 * cam.width_px)) * r
                gsd_v = 2.0 * math.tan(vfov / (2.0 * cam.height_px)) / math.cos(theta) * r
                n = dc / (2.0 * math.sqrt(gsd_h * gsd_v))
                x = n / n50
                e = 2.7 + 0.7 * x
                row.append(x**e / (1.0 + x**e))
            grid.append(row)
        out.append(grid)
    return out


def bench_compute(repeats: int, naive_repeats: int) -> dict:
    from rpa_sensor_quality.camera_db import load_database
    from rpa_sensor_quality.criteria import TARGETS, get_criteria
    from rpa_sensor_quality.envelope import envelope

    cam = load_database().get("dji_mavic_2_pro")
    bird = TARGETS["least_sandpiper"]
    crit = get_criteria("thesis")
    alt = np.linspace(1.0, 120.0, N_ALT)
    gr = np.linspace(0.0, 100.0, N_GR)
    envelope(cam, bird, crit, alt, gr, 0.5)  # warm-up
    lib, env = _time(lambda: envelope(cam, bird, crit, alt, gr, 0.5), repeats)
    print(f"  library envelope: {statistics.median(lib) * 1e3:.2f} ms median of {repeats}", flush=True)
    alt_l, gr_l = alt.tolist(), gr.tolist()
    n50 = [crit.threshold(t) for t in crit.tasks]
    naive, ref = _time(lambda: naive_envelope(cam, bird.critical_dimension_m, n50, alt_l, gr_l), naive_repeats)
    print(f"  naive loop:       {statistics.median(naive) * 1e3:.1f} ms median of {naive_repeats}", flush=True)
    max_diff = float(np.max(np.abs(np.array(ref) - env.probability)))
    assert max_diff < 1e-9, f"the naive baseline disagrees with the library by {max_diff}"
    return {"library": _stats(lib), "naive_python": _stats(naive), "max_abs_difference": max_diff, "env": env}


def bench_fill(env, repeats: int) -> dict:
    from rclpy.serialization import serialize_message

    from rpa_interfaces.srv import SensorQualityEnvelope

    serialize_message(SensorQualityEnvelope.Response())  # loads the type support once

    def with_buffers():
        res = SensorQualityEnvelope.Response()
        res.probability = array.array("f", env.probability.astype(np.float32).tobytes())
        res.gsd_avg_m = array.array("f", env.gsd_avg_m.astype(np.float32).tobytes())
        return len(serialize_message(res))

    def with_lists():
        res = SensorQualityEnvelope.Response()
        res.probability = env.probability.astype(np.float32).ravel().tolist()
        res.gsd_avg_m = env.gsd_avg_m.astype(np.float32).ravel().tolist()
        return len(serialize_message(res))

    buf, size = _time(with_buffers, repeats)
    lst, _ = _time(with_lists, max(3, repeats // 5))
    return {"array_buffers": _stats(buf), "python_lists": _stats(lst), "serialized_bytes": size}


def bench_service(repeats: int) -> dict:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(5, 95)))
    from rpa_common.testing import node_process, ros_context, wait_for

    from rpa_interfaces.srv import SensorQualityEnvelope, SensorQualityPoint

    req = SensorQualityEnvelope.Request(
        camera_id="dji_mavic_2_pro", target_height_m=0.078, target_width_m=0.031, altitude_min_m=1.0,
        altitude_max_m=120.0, altitude_steps=N_ALT, ground_range_min_m=0.0, ground_range_max_m=100.0,
        ground_range_steps=N_GR, required_probability=0.5)
    preq = SensorQualityPoint.Request(camera_id="dji_mavic_2_pro", target_height_m=0.078, target_width_m=0.031,
                                      altitude_m=10.0, ground_range_m=5.0)

    def call(client, r):
        fut = client.call_async(r)
        if not wait_for(fut.done, 20.0, interval_s=0.0005):
            raise RuntimeError("service did not answer in 20 s")
        res = fut.result()
        if not res.success:
            raise RuntimeError(res.message)
        return res

    with node_process("rpa_sensor_quality", "sensor_quality_node") as proc, ros_context("sq_bench") as node:
        env_c = node.create_client(SensorQualityEnvelope, "/sensor_quality/envelope")
        pt_c = node.create_client(SensorQualityPoint, "/sensor_quality/point")
        if not (env_c.wait_for_service(timeout_sec=30) and pt_c.wait_for_service(timeout_sec=30)):
            raise RuntimeError("services never appeared:\n" + "".join(proc.output_lines))
        for _ in range(3):
            call(env_c, req)  # warm-up (discovery, type support, first large sample)
        rt, last = _time(lambda: call(env_c, req), repeats)
        server_ms = [last.compute_time_ms]
        print(f"  envelope round trip: {statistics.median(rt) * 1e3:.1f} ms median of {repeats}", flush=True)
        for _ in range(3):
            call(pt_c, preq)
        prt, _ = _time(lambda: call(pt_c, preq), repeats)
    return {"envelope_round_trip": _stats(rt), "point_round_trip": _stats(prt),
            "server_compute_ms_last": server_ms[0],
            "fastrtps_profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")}


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    reps = 10 if quick else 50
    print(f"sensor_quality benchmark: {N_ALT} x {N_GR} grid x 3 tasks ({'quick' if quick else 'full'}); "
          "shared noisy 2-core machine", flush=True)
    print("compute ...", flush=True)
    comp = bench_compute(reps, 1 if quick else 3)
    env = comp.pop("env")
    print("response fill + serialise ...", flush=True)
    fill = bench_fill(env, reps)
    print("service round trip (node in a subprocess) ...", flush=True)
    svc = bench_service(reps)

    lib, naive = comp["library"]["median_ms"], comp["naive_python"]["median_ms"]
    rt = svc["envelope_round_trip"]["median_ms"]
    rows = [
        ("envelope compute, library (numpy)", comp["library"], f"<= {TARGET_COMPUTE_MS:g} ms",
         "PASS" if lib <= TARGET_COMPUTE_MS else "FAIL"),
        ("envelope compute, naive Python loop", comp["naive_python"], "baseline", f"x{naive / lib:.0f} slower"),
        ("response fill+serialise, array buffers", fill["array_buffers"], "", ""),
        ("response fill+serialise, Python lists", fill["python_lists"], "baseline",
         f"x{fill['python_lists']['median_ms'] / fill['array_buffers']['median_ms']:.1f} slower"),
        ("/sensor_quality/envelope round trip", svc["envelope_round_trip"], f"<= {TARGET_ROUND_TRIP_MS:g} ms",
         "PASS" if rt <= TARGET_ROUND_TRIP_MS else "FAIL"),
        ("/sensor_quality/point round trip", svc["point_round_trip"], "reference", ""),
    ]
    print(f"\n{'measurement':42s} {'median ms':>10s} {'p90 ms':>9s} {'n':>4s}  {'target':12s} result")
    print("-" * 92)
    for name, st, target, verdict in rows:
        print(f"{name:42s} {st['median_ms']:10.2f} {st['p90_ms']:9.2f} {st['n']:4d}  {target:12s} {verdict}")
    print(f"\nresponse: {fill['serialized_bytes'] / 1e6:.2f} MB serialised; naive baseline agrees to "
          f"{comp['max_abs_difference']:.1e}; machine shared with other jobs, so numbers are noisy.")

    OUT.parent.mkdir(exist_ok=True)
    result = {"benchmark": "sensor_quality", "grid": [3, N_ALT, N_GR], "quick": quick,
              "targets_ms": {"compute": TARGET_COMPUTE_MS, "round_trip": TARGET_ROUND_TRIP_MS},
              "compute": comp, "fill_serialize": fill, "service": svc,
              "ratios": {"naive_over_library": naive / lib,
                         "lists_over_buffers": fill["python_lists"]["median_ms"] / fill["array_buffers"]["median_ms"]},
              "pass": {"compute": lib <= TARGET_COMPUTE_MS, "round_trip": rt <= TARGET_ROUND_TRIP_MS},
              "note": "shared, noisy 2-core machine (other jobs running)"}
    OUT.write_text(json.dumps(result, indent=1))
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
