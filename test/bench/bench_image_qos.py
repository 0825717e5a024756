"""Images across processes at 1280x720 bgr8, 30 Hz: reliable (REP-2003, what camera_node now offers) against
best-effort publishing (what it offered before, the baseline), under the shipped Fast DDS profile (shared memory).

Each run starts a publisher in its own process (``--publish``: sensor_msgs/Image built with
``rpa_camera.image_codec.to_msg``, stamped with the wall clock just before ``publish()``, paced at 30 Hz)
and subscribes here, as the suite's consumers do, with sensor-data QoS (best effort, keep last 5). A
third row subscribes with rclpy's default QoS (reliable, keep last 10), as RViz and image_proc do:
only a reliable publisher reaches it. Per run: frames delivered (%), latency (receive time - stamp:
serialisation, transport, deserialisation, the executor) median and p95, and the publisher's own
``publish()`` call (does a reliable writer make the camera wait?). The configurations alternate over
``--rounds`` rounds so that the load of the shared machine falls on each alike.

Prints a table and writes bench_results/image_qos.json. ``--quick``: 4 s runs, one round.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "image_qos.json"
W, H, FPS = 1280, 720, 30.0


def _qos(name: str) -> object:
    from rclpy.qos import QoSProfile
    from rpa_common.qos import DRIVER_QOS, SENSOR_QOS

    return {"reliable": DRIVER_QOS, "best_effort": SENSOR_QOS, "default": QoSProfile(depth=10)}[name]


def publish(qos_name: str, frames: int, topic: str) -> int:
    """The publisher process: wait for one subscriber, send ``frames`` at 30 Hz, print a JSON line."""
    import numpy as np
    import rclpy
    from sensor_msgs.msg import Image

    from rpa_camera.image_codec import to_msg

    rclpy.init()
    node = rclpy.create_node("bench_image_qos_pub")
    pub = node.create_publisher(Image, topic, _qos(qos_name))
    img = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    t_end = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0 and time.monotonic() < t_end:
        time.sleep(0.01)
    time.sleep(0.5)  # let the match settle on both sides
    calls = []
    t0 = time.monotonic()
    for i in range(frames):
        time.sleep(max(0.0, t0 + i / FPS - time.monotonic()))
        msg = to_msg(img, "bgr8", frame_id=str(i))
        ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        t = time.perf_counter()
        pub.publish(msg)
        calls.append(time.perf_counter() - t)
    rate = frames / (time.monotonic() - t0)
    time.sleep(1.0)  # reliable repairs and late samples before the writer goes away
    print(json.dumps({"sent": frames, "rate_hz": rate, "publish_ms": [c * 1e3 for c in calls]}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))] if xs else float("nan")


def run(pub_qos: str, sub_qos: str, frames: int, index: int) -> dict:
    """One run: a publisher process with ``pub_qos``, this process subscribed with ``sub_qos``."""
    from rpa_common.testing import ros_context, wait_for
    from sensor_msgs.msg import Image

    topic = f"bench/image_qos_{index}"
    got: dict[int, float] = {}

    def on_image(m: Image) -> None:
        now = time.time_ns()
        got[int(m.header.frame_id)] = (now - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)) / 1e6

    with ros_context(f"bench_image_qos_sub{index}") as node:
        node.create_subscription(Image, topic, on_image, _qos(sub_qos))
        proc = subprocess.Popen([sys.executable, __file__, "--publish", pub_qos, "--frames", str(frames),
                                 "--topic", topic], stdout=subprocess.PIPE, text=True)
        out, _ = proc.communicate(timeout=frames / FPS + 90)
        wait_for(lambda: len(got) >= frames, 1.0)
    lines = [line for line in out.splitlines() if line.startswith("{")]
    sent = json.loads(lines[-1]) if lines else {"sent": frames, "rate_hz": 0.0, "publish_ms": []}
    lat = list(got.values())
    return {"publisher": pub_qos, "subscriber": sub_qos, "sent": sent["sent"], "received": len(got),
            "delivered_pct": 100.0 * len(got) / max(sent["sent"], 1), "rate_hz": sent["rate_hz"],
            "run_latency_median_ms": statistics.median(lat) if lat else float("nan"),
            "latency_ms": lat, "publish_ms": sent["publish_ms"]}


CONFIGS = [
    ("reliable", "best_effort", "reliable publisher (REP-2003, shipped) -> sensor-data subscriber"),
    ("best_effort", "best_effort", "best-effort publisher (before; baseline) -> sensor-data subscriber"),
    ("reliable", "default", "reliable publisher -> default-QoS subscriber (RViz, image_proc)"),
]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--publish", choices=("reliable", "best_effort"), help=argparse.SUPPRESS)
    ap.add_argument("--frames", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--topic", default="bench/image_qos", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=10.0, help="length of one run (s)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds over the configurations")
    ap.add_argument("--quick", action="store_true", help="4 s runs, one round")
    a = ap.parse_args(argv)
    if a.publish:
        return publish(a.publish, a.frames, a.topic)
    from tqdm import tqdm

    seconds, rounds = (4.0, 1) if a.quick else (a.seconds, a.rounds)
    frames = int(seconds * FPS)
    profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    print(f"{W}x{H} bgr8 ({W * H * 3 / 1e6:.1f} MB) at {FPS:g} Hz, {frames} frames x {rounds} rounds per row; "
          f"Fast DDS profile: {profile or 'NONE (Fast DDS defaults: not the shipped set-up)'}")
    runs: list[dict] = []
    jobs = [(r, c) for r in range(rounds) for c in CONFIGS]
    for i, (r, (pq, sq, _)) in enumerate(tqdm(jobs, desc="runs", unit="run")):
        runs.append({"round": r, "load_1min": round(os.getloadavg()[0], 2), **run(pq, sq, frames, i)})
    rows = []
    for pq, sq, label in CONFIGS:
        rs = [x for x in runs if (x["publisher"], x["subscriber"]) == (pq, sq)]
        lat = [v for x in rs for v in x["latency_ms"]]
        pub = [v for x in rs for v in x["publish_ms"]]
        sent, recv = sum(x["sent"] for x in rs), sum(x["received"] for x in rs)
        rows.append({"config": label, "publisher": pq, "subscriber": sq, "sent": sent, "received": recv,
                     "delivered_pct": 100.0 * recv / max(sent, 1),
                     "delivered_pct_per_run": [round(x["delivered_pct"], 1) for x in rs],
                     "pub_rate_hz": statistics.mean(x["rate_hz"] for x in rs),
                     "latency_median_ms": _pct(lat, 0.5), "latency_p95_ms": _pct(lat, 0.95),
                     "publish_median_ms": _pct(pub, 0.5), "publish_p95_ms": _pct(pub, 0.95)})
    base = rows[1]
    print(f"\nload average (1 min) during the runs: {min(x['load_1min'] for x in runs):.1f} to "
          f"{max(x['load_1min'] for x in runs):.1f} on {os.cpu_count()} cores")
    print(f"{'configuration':<68} {'delivered':>10} {'lat med':>8} {'lat p95':>8} "
          f"{'pub() med':>9} {'pub() p95':>9}")
    for x in rows:
        print(f"{x['config']:<68} {x['delivered_pct']:>9.1f}% {x['latency_median_ms']:>6.2f}ms "
              f"{x['latency_p95_ms']:>6.2f}ms {x['publish_median_ms']:>7.2f}ms {x['publish_p95_ms']:>7.2f}ms"
              f"   per run: {', '.join(f'{v:g}%' for v in x['delivered_pct_per_run'])}")
    ratio = rows[0]["latency_median_ms"] / base["latency_median_ms"]
    print(f"\nreliable / best-effort publisher, median latency: {ratio:.2f}x; "
          f"delivered {rows[0]['delivered_pct']:.1f}% vs {base['delivered_pct']:.1f}%")
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"size": [W, H], "fps": FPS, "cpus": os.cpu_count(), "frames_per_run": frames,
                               "rounds": rounds, "profile": profile, "rows": rows,
                               "latency_ratio_reliable_vs_best_effort": ratio,
                               "runs": [{k: v for k, v in x.items() if k not in ("latency_ms", "publish_ms")}
                                        for x in runs]}, indent=2))
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
