"""cnn_node in the fault suite, through a real rclpy graph (the node in its own process).

Each fault must leave the node serving, and be reported: a /diagnostics counter under its own
key (and a throttled log under the same key), a WARN/ERROR status where it lasts.

- the model file replaced on disk while loaded: WARN "replaced", model_file_changed counted,
  the loaded model keeps answering exactly as before; setting model_path to the corrupt file,
  or to a missing one, is refused at set_parameters with the reason (model_unreadable,
  model_missing), the old model still serving; a good file then loads and clears the WARN;
- a model that raises during inference (TorchScript that raises on bright inputs):
  success=false "inference failed", inference_failed counted, dark inputs still classified,
  in the service and in topic mode;
- 1000 requests a second: every one answered, the request rate reported;
- a huge region (and a 1x1 image or region): success=false, roi_outside / too_small counted;
- non-image encodings on the topic (32FC1 depth, jpeg bytes): bad_image counted, the next
  good frame classified;
- a camera that stops: ERROR "no images for N s", OK again when frames come back.
"""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rpa_common.testing import call_service, node_process, ros_context, set_parameters, wait_for

pytestmark = pytest.mark.ros

CLASSES = ["circle", "square", "stripes"]
START_TIMEOUT_S = 30.0
NODE = "cnn_faults"


# ---- fixtures -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    """A small untrained model (fixed seed) exported by rpa_cnn.export, plus model_raises.ts: the same
    network wrapped to raise on bright inputs (normalised mean > 0.5), so loading (zeros) succeeds."""
    import torch

    from rpa_cnn.export import export
    from rpa_cnn.model import ModelConfig, build_model

    torch.manual_seed(3)
    cfg = ModelConfig(num_classes=len(CLASSES), filters=8, dense=16, input_size=32)
    model = build_model(cfg).eval()
    out = tmp_path_factory.mktemp("cnn_fault_model")
    export(model, CLASSES, cfg.to_dict(), out, input_size=cfg.input_size, channels=cfg.channels)

    class Raises(torch.nn.Module):
        def __init__(self, inner) -> None:
            super().__init__()
            self.inner = inner

        def forward(self, x):
            if bool(x.mean() > 0.5):
                raise RuntimeError("simulated model failure")
            return self.inner(x)

    inner = torch.jit.trace(model, torch.zeros(1, cfg.channels, 32, 32))
    torch.jit.script(Raises(inner)).save(str(out / "model_raises.ts"))
    return out


@pytest.fixture(scope="module")
def ros():
    with ros_context("cnn_faults_test") as node:
        yield node


@pytest.fixture(scope="module")
def node(model_dir, ros, tmp_path_factory):
    """One cnn_node on its own copy of the model (the tests replace the file), topic mode, 20 Hz cap,
    ERROR after 1 s without images."""
    own = tmp_path_factory.mktemp("own_model")
    for f in ("model.onnx", "model.json"):
        shutil.copy(model_dir / f, own / f)
    args = ["--ros-args", "-r", f"__node:={NODE}", "-p", f"model_path:={own / 'model.onnx'}", "-p", "rate_hz:=20.0",
            "-p", "health_no_frames_s:=1.0", "-p", "top_k:=3"]
    with node_process("rpa_cnn", "cnn_node", args=args) as proc:
        client = _client(ros, f"/{NODE}/classify")
        diag = Diag(ros, NODE)
        if not client.wait_for_service(timeout_sec=START_TIMEOUT_S):
            pytest.fail("cnn_node did not offer its classify service:\n" + "".join(proc.output_lines))
        yield proc, client, diag, own
        diag.close()
    ros.destroy_client(client)


@pytest.fixture(scope="module")
def reference(model_dir):
    from rpa_cnn.infer import Classifier

    return Classifier.load(str(model_dir / "model.onnx"), backend="onnxruntime", threads=1)


# ---- helpers ------------------------------------------------------------------------------------
def _client(node, name, depth: int = 10):
    from rpa_cnn.cnn_node import service_qos
    from rpa_interfaces.srv import Classify

    return node.create_client(Classify, name, qos_profile=service_qos(depth))


def _frame(seed: int, w: int = 64, h: int = 48, value: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if value is not None:
        return np.full((h, w, 3), value, np.uint8)
    return rng.integers(0, 255, (h, w, 3), dtype=np.uint8)


def _request(img: np.ndarray, roi=None, top_k: int = 3):
    from rpa_camera.image_codec import to_msg
    from rpa_interfaces.srv import Classify

    req = Classify.Request()
    req.image = to_msg(img, "bgr8")
    if roi is not None:
        req.roi.x_offset, req.roi.y_offset, req.roi.width, req.roi.height = roi
    req.top_k = top_k
    return req


def _matches(resp, expected) -> bool:
    return (resp.success and list(resp.class_ids) == [e[0] for e in expected]
            and np.allclose(list(resp.scores), [e[2] for e in expected], atol=1e-5))


class Diag:
    """The latest /diagnostics status of one node: level, message and values."""

    def __init__(self, node, node_name: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rpa_common.qos import RELIABLE_QOS

        self.prefix = f"{node_name}:"
        self.latest = None
        self.count = 0
        self._node = node
        self._sub = node.create_subscription(DiagnosticArray, "/diagnostics", self._on, RELIABLE_QOS)

    def _on(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith(self.prefix):
                self.latest = st
                self.count += 1

    def value(self, key: str, default: str = "") -> str:
        for kv in (self.latest.values if self.latest is not None else []):
            if kv.key == key:
                return kv.value
        return default

    def counter(self, key: str) -> int:
        return int(self.value(key, "0"))

    def fresh(self, timeout_s: float = 5.0) -> None:
        """Wait for a status published after now (they come once a second)."""
        n0 = self.count
        assert wait_for(lambda: self.count > n0, timeout_s), "no /diagnostics"

    def level_is(self, level: int, needle: str = "") -> bool:
        return self.latest is not None and self.latest.level == level and needle in self.latest.message

    def close(self) -> None:
        self._node.destroy_subscription(self._sub)


def _publisher(ros):
    from rpa_common.qos import SENSOR_QOS
    from sensor_msgs.msg import Image

    return ros.create_publisher(Image, "/image_in", SENSOR_QOS)


class Camera:
    """Frames on /image_in at 20 Hz from a thread, while ``running``."""

    def __init__(self, ros) -> None:
        self.pub = _publisher(ros)
        self._ros = ros
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Camera:
        from rpa_camera.image_codec import to_msg

        self._stop.clear()

        def run():
            while not self._stop.is_set():
                self.pub.publish(to_msg(_frame(5, 32, 24), "bgr8"))
                self._stop.wait(0.05)

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2)

    def close(self) -> None:
        self.stop()
        self._ros.destroy_publisher(self.pub)


def _classifications(ros, sink: list):
    from rpa_common.qos import RELIABLE_QOS
    from vision_msgs.msg import Classification

    return ros.create_subscription(Classification, "/classification", sink.append, RELIABLE_QOS)


# ---- the faults -----------------------------------------------------------------------------------
def test_too_small_and_huge_regions_are_refused_and_counted(node, reference):
    proc, client, diag, _ = node
    img = _frame(1)
    cases = [(_request(_frame(2, 1, 1)), "image 1x1 is smaller than min_input_px 8", "too_small"),
             (_request(img, roi=(10, 10, 1, 1)), "region 1x1 is smaller than min_input_px 8", "too_small"),
             (_request(img, roi=(0, 0, 4_000_000_000, 4_000_000_000)), "outside the 64x48 image", "roi_outside"),
             (_request(img, roi=(4_000_000_000, 4_000_000_000, 16, 16)), "outside", "roi_outside")]
    diag.fresh()
    before = {k: diag.counter(k) for _, _, k in cases}
    for req, needle, _ in cases:
        resp = call_service(client, req)
        assert not resp.success and needle in resp.message, resp.message
        assert list(resp.labels) == []
        assert _matches(call_service(client, _request(img)), reference.classify(img, top_k=3))
    assert _matches(call_service(client, _request(img, roi=(0, 0, 8, 8))), reference.classify(img, (0, 0, 8, 8), 3))
    diag.fresh()
    assert diag.counter("too_small") == before["too_small"] + 2
    assert diag.counter("roi_outside") == before["roi_outside"] + 2
    assert proc.poll() is None


def test_a_thousand_requests_a_second_are_all_answered(node, ros, reference):
    """The node's request queue (request_queue_depth, 1000) holds the burst; the client needs a queue as
    deep on its side (with ROS 2's default depth of 10 on both sides, 67 of 1000 were answered)."""
    proc, _, diag, _ = node
    client = _client(ros, f"/{NODE}/classify", depth=1000)
    assert client.wait_for_service(timeout_sec=10.0)
    img = _frame(3, 32, 32)
    expected = reference.classify(img, top_k=3)
    diag.fresh()
    r0 = diag.counter("requests")
    req = _request(img)
    futures = []
    t0 = time.monotonic()
    for i in range(1000):  # paced at 1 kHz
        futures.append(client.call_async(req))
        lag = t0 + (i + 1) / 1000.0 - time.monotonic()
        if lag > 0:
            time.sleep(lag)
    sent_s = time.monotonic() - t0
    assert wait_for(lambda: all(f.done() for f in futures), 120.0), \
        f"{sum(f.done() for f in futures)} of 1000 answered"
    answered_s = time.monotonic() - t0
    assert all(_matches(f.result(), expected) for f in futures)
    assert sent_s < 3.0, sent_s  # the client really sent them at about 1 kHz
    diag.fresh()
    assert diag.counter("requests") >= r0 + 1000
    ros.destroy_client(client)
    assert proc.poll() is None, answered_s


def test_non_image_encodings_on_the_topic_are_counted_and_good_frames_go_on(node, ros):
    from sensor_msgs.msg import Image

    from rpa_camera.image_codec import to_msg

    proc, _, diag, _ = node
    got: list = []
    sub = _classifications(ros, got)
    pub = _publisher(ros)
    try:
        diag.fresh()
        bad0 = diag.counter("bad_image")
        depth = Image(height=24, width=32, encoding="32FC1", step=32 * 4, data=bytes(24 * 32 * 4))
        jpeg = Image(height=1, width=100, encoding="jpeg", step=100, data=b"\xff\xd8\xff" + bytes(97))
        for i, bad in enumerate((depth, jpeg)):
            stamp = 5000 + i

            def bad_then_good(bad=bad, stamp=stamp):
                pub.publish(bad)
                time.sleep(0.1)  # one frame per rate period (20 Hz): the bad one is not replaced
                good = to_msg(_frame(4, 32, 24), "bgr8")
                good.header.stamp.sec = stamp
                pub.publish(good)
                return any(m.header.stamp.sec == stamp for m in got)

            assert wait_for(bad_then_good, 10.0, interval_s=0.2)
        diag.fresh()
        assert diag.counter("bad_image") >= bad0 + 2
        assert "unsupported image encoding" in diag.value("last error")
    finally:
        ros.destroy_subscription(sub)
        ros.destroy_publisher(pub)
    assert proc.poll() is None


def test_a_camera_that_stops_is_an_error_until_frames_come_back(node, ros):
    from rpa_common.diagnostics import ERROR, OK

    proc, _, diag, _ = node
    cam = Camera(ros).start()
    try:
        assert wait_for(lambda: diag.level_is(OK), 10.0), diag.latest
        cam.stop()
        assert wait_for(lambda: diag.level_is(ERROR, "no images for"), 5.0), diag.latest
        cam.start()
        assert wait_for(lambda: diag.level_is(OK), 10.0), diag.latest
    finally:
        cam.close()
    assert proc.poll() is None


def test_model_file_replaced_while_loaded_and_bad_model_paths_refused(node, ros, reference, model_dir):
    proc = node[0]
    img = _frame(6)
    expected = reference.classify(img, top_k=3)
    cam = Camera(ros).start()  # frames flowing: no "no images" ERROR hides the WARN
    try:
        _replaced_while_loaded(ros, node, img, expected, model_dir)
    finally:
        cam.close()
    assert proc.poll() is None


def _replaced_while_loaded(ros, node, img, expected, model_dir) -> None:
    from rpa_common.diagnostics import OK, WARN

    _, client, diag, own = node
    assert wait_for(lambda: diag.level_is(OK), 10.0), diag.latest
    assert _matches(call_service(client, _request(img)), expected)
    model = own / "model.onnx"
    model.write_bytes(b"this is not an ONNX model any more")
    assert wait_for(lambda: diag.level_is(WARN, "was replaced on disk"), 10.0), diag.latest
    assert diag.counter("model_file_changed") == 1
    for _ in range(3):  # the model in memory keeps serving
        assert _matches(call_service(client, _request(img)), expected)
    # set_parameters to the corrupt file, or a missing one: refused with the reason, old model serving
    res = set_parameters(ros, NODE, {"model_path": str(model)})
    assert not res[0].successful and "ONNX Runtime cannot load it" in res[0].reason, res[0].reason
    assert "the loaded model keeps serving" in res[0].reason
    res = set_parameters(ros, NODE, {"model_path": str(own / "gone.onnx")})
    assert not res[0].successful and "does not exist" in res[0].reason
    assert _matches(call_service(client, _request(img)), expected)
    diag.fresh()
    assert diag.counter("model_unreadable") == 1 and diag.counter("model_missing") == 1
    assert diag.counter("model_file_changed") == 1  # reported once per change, not every second
    # a good file again, then set: loaded, the WARN clears
    shutil.copy(model_dir / "model.onnx", model)
    res = set_parameters(ros, NODE, {"model_path": str(model)})
    assert res[0].successful, res[0].reason
    assert wait_for(lambda: diag.level_is(OK), 10.0), diag.latest
    assert _matches(call_service(client, _request(img)), expected)


def test_a_model_that_raises_during_inference(ros, model_dir):
    from rpa_camera.image_codec import to_msg

    name = "cnn_raises"
    args = ["--ros-args", "-r", f"__node:={name}", "-p", f"model_path:={model_dir / 'model_raises.ts'}",
            "-p", "backend:=torch", "-p", "rate_hz:=20.0"]
    with node_process("rpa_cnn", "cnn_node", args=args) as proc:
        client = _client(ros, f"/{name}/classify")
        diag = Diag(ros, name)
        got: list = []
        sub = _classifications(ros, got)
        pub = _publisher(ros)
        try:
            assert client.wait_for_service(timeout_sec=START_TIMEOUT_S), "".join(proc.output_lines)
            for _ in range(2):
                resp = call_service(client, _request(_frame(7, value=255)))
                assert not resp.success and resp.message.startswith("inference failed: "), resp.message
                assert "simulated model failure" in resp.message
                assert call_service(client, _request(_frame(7, value=0))).success
            # topic mode: bright frames fail and are counted, the dark frame after them is classified
            def bright_then_dark():
                pub.publish(to_msg(_frame(8, 32, 24, value=255), "bgr8"))
                time.sleep(0.1)
                dark = to_msg(_frame(8, 32, 24, value=0), "bgr8")
                dark.header.stamp.sec = 777
                pub.publish(dark)
                return any(m.header.stamp.sec == 777 for m in got)

            assert wait_for(bright_then_dark, 10.0, interval_s=0.2)
            diag.fresh()
            assert diag.counter("inference_failed") >= 3
            assert "simulated model failure" in diag.value("last error")
        finally:
            ros.destroy_subscription(sub)
            ros.destroy_publisher(pub)
            diag.close()
            ros.destroy_client(client)
        assert proc.poll() is None
