"""Benchmark: cnn_node, the classify service and the topic mode, against the in-process call.

Measures, in one run on this machine, with the thesis baseline model (32x32 input, 3x3 x 32
filters, 2 classes; untrained weights, fixed seed: the cost does not depend on the weights)
exported by rpa_cnn.export, ONNX Runtime, one thread:

1. the in-process ``Classifier.classify`` of a 640x480 bgr8 frame (the baseline: resize,
   normalise, model), and the same after decoding a sensor_msgs/Image (what the node adds
   before the model);
2. the ``/cnn_node/classify`` round trip for that frame through a real rclpy graph (node in
   a subprocess, client here): goal p95 <= 20 ms;
3. the topic node's sustained rate with a 640x480 publisher at 60 Hz: uncapped
   (``rate_hz`` 0: the node's capacity, goal >= 30 Hz) and with the default 30 Hz cap.

Prints a table and writes bench_results/cnn_node.json. ``--quick`` does fewer repeats;
``--model PATH`` benchmarks an exported model (.onnx/.ts) instead of the generated one.
"""

from __future__ import annotations

import json
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "cnn_node.json"
W, H = 640, 480
TARGET_P95_MS = 20.0
TARGET_RATE_HZ = 30.0
PUBLISH_HZ = 60.0


def _stats(samples_ms: list[float]) -> dict:
    ms = sorted(samples_ms)
    return {"median_ms": statistics.median(ms), "p95_ms": ms[min(len(ms) - 1, int(0.95 * len(ms)))],
            "min_ms": ms[0], "n": len(ms)}


def make_model(out_dir: Path) -> Path:
    import torch

    from rpa_cnn.export import export
    from rpa_cnn.model import ModelConfig, build_model

    torch.manual_seed(0)
    cfg = ModelConfig()  # thesis Table 5.5 baseline
    model = build_model(cfg).eval()
    export(model, ["cat", "dog"], cfg.to_dict(), out_dir, input_size=cfg.input_size, channels=cfg.channels)
    return out_dir / "model.onnx"


def frame() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 255, (H, W, 3), dtype=np.uint8)


def bench_in_process(model_path: Path, repeats: int) -> dict:
    from rpa_camera.image_codec import image_to_array, to_bgr, to_msg
    from rpa_cnn.infer import Classifier

    clf = Classifier.load(str(model_path), backend="onnxruntime" if model_path.suffix == ".onnx" else "torch",
                          threads=1)
    img = frame()
    msg = to_msg(img, "bgr8")
    for _ in range(20):
        clf.classify(img)
    plain, decoded = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        clf.classify(img)
        plain.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        clf.classify(to_bgr(image_to_array(msg), "bgr8"))
        decoded.append((time.perf_counter() - t0) * 1e3)
    return {"classify": _stats(plain), "decode_and_classify": _stats(decoded)}


def _env() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(5, 95)))


def bench_service(model_path: Path, repeats: int) -> dict:
    _env()
    from rpa_common.testing import node_process, ros_context, wait_for

    from rpa_camera.image_codec import to_msg
    from rpa_interfaces.srv import Classify

    req = Classify.Request()
    req.image = to_msg(frame(), "bgr8")
    backend = "onnxruntime" if model_path.suffix == ".onnx" else "torch"

    def call(client):
        fut = client.call_async(req)
        if not wait_for(fut.done, 20.0, interval_s=0.0002):
            raise RuntimeError("service did not answer in 20 s")
        res = fut.result()
        if not res.success:
            raise RuntimeError(res.message)
        return res

    params = {"model_path": str(model_path), "backend": backend, "threads": 1, "topic_mode": False}
    with node_process("rpa_cnn", "cnn_node", params=params) as proc, ros_context("cnn_bench") as node:
        client = node.create_client(Classify, "/cnn_node/classify")
        if not client.wait_for_service(timeout_sec=30):
            raise RuntimeError("service never appeared:\n" + "".join(proc.output_lines))
        for _ in range(10):
            call(client)  # warm-up (discovery, type support, first large sample)
        rt, server = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = call(client)
            rt.append((time.perf_counter() - t0) * 1e3)
            server.append(res.latency_ms)
    return {"round_trip": _stats(rt), "server_latency": _stats(server)}


def bench_topic(model_path: Path, rate_hz: float, seconds: float) -> dict:
    _env()
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from rpa_common.testing import node_process, ros_context, wait_for
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Classification

    from rpa_camera.image_codec import to_msg

    backend = "onnxruntime" if model_path.suffix == ".onnx" else "torch"
    params = {"model_path": str(model_path), "backend": backend, "threads": 1, "rate_hz": rate_hz}
    img = frame()
    with node_process("rpa_cnn", "cnn_node", params=params) as proc, ros_context("cnn_bench_topic") as node:
        got: list[float] = []
        node.create_subscription(Classification, "/classification", lambda m: got.append(time.monotonic()),
                                 RELIABLE_QOS)
        pub = node.create_publisher(Image, "/image_in", SENSOR_QOS)
        if not wait_for(lambda: node.count_subscribers("/image_in") > 0 and node.count_publishers(
                "/classification") > 0, 30.0):
            raise RuntimeError("cnn_node never subscribed:\n" + "".join(proc.output_lines))
        stop = threading.Event()
        sent = [0]

        def publisher():
            period = 1.0 / PUBLISH_HZ
            nxt = time.monotonic()
            while not stop.is_set():
                pub.publish(to_msg(img, "bgr8"))
                sent[0] += 1
                nxt += period
                stop.wait(max(0.0, nxt - time.monotonic()))

        t = threading.Thread(target=publisher, daemon=True)
        t.start()
        try:
            if not wait_for(lambda: len(got) >= 10, 30.0):
                raise RuntimeError("no classifications:\n" + "".join(proc.output_lines))
            t0, n0, s0 = time.monotonic(), len(got), sent[0]
            time.sleep(seconds)  # the measurement window itself (not a wait for a condition)
            t1, n1, s1 = time.monotonic(), len(got), sent[0]
        finally:
            stop.set()
            t.join(2)
    return {"rate_hz_param": rate_hz, "classified_hz": (n1 - n0) / (t1 - t0), "published_hz": (s1 - s0) / (t1 - t0),
            "window_s": t1 - t0, "classified": n1 - n0, "published": s1 - s0}


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    reps = 50 if quick else 300
    seconds = 3.0 if quick else 10.0
    model_arg = argv[argv.index("--model") + 1] if "--model" in argv else None
    print(f"cnn_node benchmark: {W}x{H} bgr8 frames ({'quick' if quick else 'full'}); shared noisy 2-core machine",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        model_path = Path(model_arg) if model_arg else make_model(Path(tmp))
        print("in-process Classifier ...", flush=True)
        inproc = bench_in_process(model_path, reps)
        print("service round trip (node in a subprocess) ...", flush=True)
        svc = bench_service(model_path, reps)
        print(f"topic mode, uncapped, publisher at {PUBLISH_HZ:g} Hz ...", flush=True)
        free = bench_topic(model_path, 0.0, seconds)
        print("topic mode, 30 Hz cap ...", flush=True)
        capped = bench_topic(model_path, 30.0, seconds)

    p95 = svc["round_trip"]["p95_ms"]
    rows = [
        ("in-process classify (baseline)", inproc["classify"], "baseline", ""),
        ("in-process decode Image + classify", inproc["decode_and_classify"], "", ""),
        ("/cnn_node/classify round trip", svc["round_trip"], f"p95 <= {TARGET_P95_MS:g} ms",
         "PASS" if p95 <= TARGET_P95_MS else "FAIL"),
        ("  its server-side latency_ms", svc["server_latency"], "", ""),
    ]
    print(f"\n{'measurement (640x480)':40s} {'median ms':>10s} {'p95 ms':>9s} {'n':>5s}  {'target':16s} result")
    print("-" * 96)
    for name, st, target, verdict in rows:
        print(f"{name:40s} {st['median_ms']:10.2f} {st['p95_ms']:9.2f} {st['n']:5d}  {target:16s} {verdict}")
    overhead = svc["round_trip"]["median_ms"] - inproc["classify"]["median_ms"]
    print(f"service overhead over the in-process call: {overhead:.2f} ms median (transport of a 0.9 MB image, "
          "decode, response)")
    print(f"\n{'topic mode':40s} {'classified Hz':>14s} {'published Hz':>13s}  {'target':16s} result")
    print("-" * 96)
    ok_rate = free["classified_hz"] >= TARGET_RATE_HZ
    for name, r, target, verdict in (
            ("uncapped (rate_hz 0)", free, f">= {TARGET_RATE_HZ:g} Hz", "PASS" if ok_rate else "FAIL"),
            ("capped (rate_hz 30)", capped, "<= 30 Hz", "PASS" if capped["classified_hz"] <= 30 * 1.05 else "FAIL")):
        print(f"{name:40s} {r['classified_hz']:14.1f} {r['published_hz']:13.1f}  {target:16s} {verdict}")
    print(f"in-process ceiling: {1000.0 / inproc['decode_and_classify']['median_ms']:.0f} Hz (decode + classify, "
          "one thread); machine shared with other jobs, so numbers are noisy.")

    OUT.parent.mkdir(exist_ok=True)
    result = {"benchmark": "cnn_node", "frame": [W, H], "quick": quick, "model": str(model_arg or "thesis baseline"),
              "targets": {"round_trip_p95_ms": TARGET_P95_MS, "topic_rate_hz": TARGET_RATE_HZ},
              "in_process": inproc, "service": svc, "topic_uncapped": free, "topic_capped_30": capped,
              "pass": {"round_trip_p95": p95 <= TARGET_P95_MS, "topic_rate": ok_rate},
              "note": "shared, noisy 2-core machine (other jobs running)"}
    OUT.write_text(json.dumps(result, indent=1))
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
