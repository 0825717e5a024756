"""Camera ingest at 1280x720 bgr8: can camera_node publish 30 fps, and what does a frame cost?

1. Filling sensor_msgs/Image: ``image_codec.to_msg`` (one copy into the message's
   array.array) against the baseline ``msg.data = array.tobytes()`` (measured in this run).
2. ``publish()`` of a 1280x720 bgr8 Image in this process (serialisation into the RMW).
3. End to end: ``camera_node`` in its own process (sim source, and an image-folder source
   with no rendering cost, at 30 fps and at 60 fps to show the headroom), this process
   subscribed to camera/image_raw (sensor-data QoS) and /diagnostics: the node's own
   published rate, the rate received here, and latency (receive time - stamp).

The machine is shared with other engineers' jobs on 2 cores: numbers are noisy; medians.
Prints a table and writes bench_results/camera.json. ``--quick``: shorter runs.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "camera.json"
W, H = 1280, 720


def _stats(xs: list[float]) -> dict[str, float]:
    xs = sorted(xs)
    return {"median_ms": statistics.median(xs) * 1e3, "p90_ms": xs[int(0.9 * (len(xs) - 1))] * 1e3, "n": len(xs)}


def bench_fill(n: int) -> dict[str, dict[str, float]]:
    from sensor_msgs.msg import Image

    from rpa_camera.image_codec import to_msg

    a = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    new, old = [], []
    for _ in range(n):
        t = time.perf_counter()
        to_msg(a, "bgr8")
        new.append(time.perf_counter() - t)
        t = time.perf_counter()
        m = Image()
        m.height, m.width, m.encoding, m.step = H, W, "bgr8", W * 3
        m.data = a.tobytes()
        old.append(time.perf_counter() - t)
    return {"to_msg (array.array, one copy)": _stats(new), "baseline: msg.data = tobytes()": _stats(old)}


def bench_publish(n: int) -> dict[str, float]:
    import rclpy
    from rpa_common.qos import SENSOR_QOS

    from rpa_camera.image_codec import to_msg

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_camera_pub", context=ctx)
    from sensor_msgs.msg import Image

    pub = node.create_publisher(Image, "bench/image_raw", SENSOR_QOS)
    msg = to_msg(np.zeros((H, W, 3), np.uint8), "bgr8")
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        pub.publish(msg)
        ts.append(time.perf_counter() - t)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return _stats(ts)


def bench_node(name: str, params: dict, seconds: float) -> dict[str, object]:
    from diagnostic_msgs.msg import DiagnosticArray
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from rpa_common.stamps import header_stamp_ns
    from rpa_common.testing import node_process, ros_context, wait_for
    from sensor_msgs.msg import Image

    recv: list[tuple[float, int, int]] = []  # (receive wall s, stamp ns, seq-ish)
    diags: list[dict[str, str]] = []

    def on_image(m: Image) -> None:
        recv.append((time.time(), header_stamp_ns(m), len(recv)))

    def on_diag(d: DiagnosticArray) -> None:
        for s in d.status:
            if s.name == "camera_node: camera":
                diags.append({kv.key: kv.value for kv in s.values} | {"_msg": s.message})

    print(f"  {name}: camera_node {params} for {seconds:g} s ...", flush=True)
    with ros_context("bench_camera_sub") as node:
        node.create_subscription(Image, "camera/image_raw", on_image, SENSOR_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
        with node_process("rpa_camera", "camera_node", params=params) as proc:
            if not wait_for(lambda: len(recv) > 5, 60.0):
                raise SystemExit("bench_camera: no image from camera_node:\n" + "\n".join(proc.output_lines))
            time.sleep(1.5)  # warm-up
            n0, d0, t0 = len(recv), len(diags), time.time()
            time.sleep(seconds)
            n1, d1, t1 = len(recv), len(diags), time.time()
    window = recv[n0:n1]
    lat = [(r - s / 1e9) for r, s, _ in window]
    node_fps = [float(d["fps"]) for d in diags[d0:d1] if "fps" in d]
    last = diags[d1 - 1] if d1 > 0 else {}
    first = diags[d0] if d0 < len(diags) else {}

    def delta(key: str) -> int:
        return int(last.get(key, 0)) - int(first.get(key, 0)) if last and first else 0

    return {
        "received_fps": len(window) / (t1 - t0),
        "node_fps_median": statistics.median(node_fps) if node_fps else float("nan"),
        "latency_median_ms": statistics.median(lat) * 1e3 if lat else float("nan"),
        "latency_p90_ms": sorted(lat)[int(0.9 * (len(lat) - 1))] * 1e3 if lat else float("nan"),
        "drops": delta("drops"),
        "render_ms": float(last.get("render ms", "nan")),
        "status": last.get("_msg", ""),
    }


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n = 20 if quick else 60
    secs = 4.0 if quick else 8.0
    print(f"camera benchmark, {W}x{H} bgr8 ({'quick' if quick else 'full'}); shared noisy 2-core machine; "
          f"FASTRTPS_DEFAULT_PROFILES_FILE={os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '(unset)')}")
    print("msg fill ...", flush=True)
    fill = bench_fill(n)
    print("publish ...", flush=True)
    pub = bench_publish(n)
    folder = Path(tempfile.mkdtemp(prefix="bench_camera_"))
    rng = np.random.default_rng(1)
    for i in range(8):
        cv2.imwrite(str(folder / f"f{i:02d}.png"), rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    base = {"width": W, "height": H, "encoding": "bgr8"}
    runs = {
        "sim 30 fps (defaults)": bench_node("sim", {"source": "sim", "fps": 30.0, **base}, secs),
        "folder 30 fps": bench_node("folder", {"source": str(folder), "fps": 30.0, **base}, secs),
        "folder 60 fps (headroom)": bench_node("folder60", {"source": str(folder), "fps": 60.0, **base}, secs),
    }

    print(f"\n{'per frame, 1280x720 bgr8':40s} {'median ms':>10s} {'p90 ms':>8s} {'n':>4s}")
    print("-" * 66)
    for k, st in {**fill, "publish() in-process": pub}.items():
        print(f"{k:40s} {st['median_ms']:10.2f} {st['p90_ms']:8.2f} {st['n']:4d}")
    ratio = fill["baseline: msg.data = tobytes()"]["median_ms"] / max(fill["to_msg (array.array, one copy)"][
        "median_ms"], 1e-9)
    print(f"to_msg is {ratio:.2f}x the speed of the tobytes() baseline (same run)")
    print(f"\n{'camera_node -> subscriber process':28s} {'node fps':>9s} {'recv fps':>9s} {'lat med ms':>11s} "
          f"{'lat p90 ms':>11s} {'drops':>6s} {'render ms':>10s}")
    print("-" * 92)
    for k, r in runs.items():
        print(f"{k:28s} {r['node_fps_median']:9.2f} {r['received_fps']:9.2f} {r['latency_median_ms']:11.1f} "
              f"{r['latency_p90_ms']:11.1f} {r['drops']:6d} {r['render_ms']:10.1f}")
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"size": [W, H], "quick": quick, "fill": fill, "publish": pub, "fill_ratio": ratio,
                               "nodes": runs, "note": "shared 2-core machine, noisy"}, indent=1))
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
