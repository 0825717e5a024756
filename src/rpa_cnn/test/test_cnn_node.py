"""cnn_node through rclpy: the node runs in its own process, the test talks to it over ROS.

- the ~/classify round trip returns what the model itself predicts in-process (whole image,
  a region, mono and RGB input);
- bad requests (unknown encoding, data of the wrong size, a region outside the image, an
  empty image) answer success=false with a message, and the node keeps serving;
- topic mode: Classification messages carry the image's stamp, the rate cap holds with a
  faster publisher (newer frames replace pending ones, counted as drops), the overlay is
  published only while subscribed, vision_info is latched;
- a missing model: the node starts, answers "no model loaded: ...", reports ERROR, and
  loads the model when model_path is set.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rpa_common.testing import call_service, node_process, ros_context, wait_for

infer = pytest.importorskip("rpa_cnn.infer", reason="rpa_cnn.infer (C1) not present yet")
export_mod = pytest.importorskip("rpa_cnn.export", reason="rpa_cnn.export (C1) not present yet")

CLASSES = ["circle", "square", "stripes"]
START_TIMEOUT_S = 30.0


# ---- fixtures -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    """A small untrained model (fixed seed) exported by rpa_cnn.export: what `train` writes."""
    import torch

    from rpa_cnn.model import ModelConfig, build_model

    torch.manual_seed(3)
    cfg = ModelConfig(num_classes=len(CLASSES), filters=8, dense=16, input_size=32)
    model = build_model(cfg).eval()
    out = tmp_path_factory.mktemp("cnn_model")
    export_mod.export(model, CLASSES, cfg.to_dict(), out, input_size=cfg.input_size, channels=cfg.channels)
    assert (out / "model.onnx").is_file() and (out / "model.json").is_file()
    return out


@pytest.fixture(scope="module")
def reference(model_dir):
    """The same model, in-process: the answer the node must give."""
    return infer.Classifier.load(str(model_dir / "model.onnx"), backend="onnxruntime", threads=1)


@pytest.fixture(scope="module")
def ros():
    with ros_context("cnn_node_test") as node:
        yield node


@pytest.fixture(scope="module")
def cnn(model_dir, ros):
    """One cnn_node (topic mode, 10 Hz cap) shared by the tests of this module."""
    params = {"model_path": str(model_dir / "model.onnx"), "backend": "onnxruntime", "threads": 1,
              "top_k": 2, "rate_hz": 10.0}
    with node_process("rpa_cnn", "cnn_node", params=params) as proc:
        client = _client(ros, "/cnn_node/classify")
        if not client.wait_for_service(timeout_sec=START_TIMEOUT_S):
            pytest.fail("cnn_node did not offer /cnn_node/classify:\n" + "".join(proc.output_lines))
        yield proc, client
    ros.destroy_client(client)


# ---- helpers ------------------------------------------------------------------------------------
def _client(node, name):
    from rpa_interfaces.srv import Classify

    return node.create_client(Classify, name)


def _frame(seed: int, w: int = 640, h: int = 480) -> np.ndarray:
    """A BGR frame with structure (so the model's answer depends on the region)."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    img[(xx // 40 + yy // 40) % 2 == 0] //= 3
    img[: h // 2, : w // 2] = (20, 200, 40)
    return img


def _request(img: np.ndarray, encoding: str = "bgr8", roi=None, top_k: int = 0):
    from rpa_camera.image_codec import convert, to_msg
    from rpa_interfaces.srv import Classify

    req = Classify.Request()
    req.image = to_msg(convert(img, "bgr8", encoding), encoding)
    if roi is not None:
        req.roi.x_offset, req.roi.y_offset, req.roi.width, req.roi.height = roi
    req.top_k = top_k
    return req


def _assert_matches(resp, expected):
    assert resp.success, resp.message
    assert list(resp.class_ids) == [e[0] for e in expected]
    assert list(resp.labels) == [e[1] for e in expected]
    np.testing.assert_allclose(list(resp.scores), [e[2] for e in expected], atol=1e-5)
    assert resp.latency_ms > 0


class Diag:
    """The latest /diagnostics status of cnn_node, as a dict of its values."""

    def __init__(self, node, node_name="cnn_node"):
        from diagnostic_msgs.msg import DiagnosticArray
        from rpa_common.qos import RELIABLE_QOS

        self.prefix = f"{node_name}:"
        self.latest = None
        self.count = 0
        self._sub = node.create_subscription(DiagnosticArray, "/diagnostics", self._on, RELIABLE_QOS)
        self._node = node

    def _on(self, msg):
        for st in msg.status:
            if st.name.startswith(self.prefix):
                self.latest = st
                self.count += 1

    def value(self, key, default=None):
        if self.latest is None:
            return default
        for kv in self.latest.values:
            if kv.key == key:
                return kv.value
        return default

    def counter(self, key) -> int:
        return int(self.value(key, "0"))

    def close(self):
        self._node.destroy_subscription(self._sub)


# ---- the service -----------------------------------------------------------------------------------
def test_service_round_trip_matches_the_model_in_process(cnn, reference):
    _, client = cnn
    img = _frame(1)
    _assert_matches(call_service(client, _request(img, top_k=3)), reference.classify(img, top_k=3))
    # top_k 0 -> the node's parameter (2); the same image as RGB and as mono gives the model's answer for those
    _assert_matches(call_service(client, _request(img, "rgb8")), reference.classify(img, top_k=2))
    from rpa_camera.image_codec import to_gray

    _assert_matches(call_service(client, _request(img, "mono8", top_k=1)),
                    reference.classify(to_gray(img, "bgr8"), top_k=1))


def test_service_region_of_interest_is_classified_alone(cnn, reference):
    _, client = cnn
    img = _frame(2)
    roi = (320, 240, 200, 160)
    expected = reference.classify(img, roi=roi, top_k=3)
    _assert_matches(call_service(client, _request(img, roi=roi, top_k=3)), expected)
    crop = np.ascontiguousarray(img[240:400, 320:520])
    _assert_matches(call_service(client, _request(crop, top_k=3)), expected)


def test_service_bad_requests_answer_false_and_the_node_keeps_serving(cnn, reference):
    proc, client = cnn
    img = _frame(3, 64, 48)
    good = reference.classify(img, top_k=1)

    bad_encoding = _request(img)
    bad_encoding.image.encoding = "yuv422"
    wrong_size = _request(img)
    wrong_size.image.height = 60  # data holds 48 rows
    empty = _request(img)
    empty.image.height = empty.image.width = empty.image.step = 0
    empty.image.data = []
    cases = {
        "encoding": (bad_encoding, "yuv422"),
        "size": (wrong_size, "bytes"),
        "roi": (_request(img, roi=(40, 10, 30, 10)), "outside"),
        "empty": (empty, "no pixels"),
    }
    for what, (req, needle) in cases.items():
        resp = call_service(client, req)
        assert not resp.success, what
        assert needle in resp.message, (what, resp.message)
        assert list(resp.labels) == []
        _assert_matches(call_service(client, _request(img, top_k=1)), good)
    assert proc.poll() is None


# ---- topic mode -------------------------------------------------------------------------------------
def _assert_stamped_and_capped(got: list, sent: dict, expected: list) -> None:
    """Every result carries the stamp (and frame) of an image that was sent, and the results come
    at the 10 Hz cap with frames at 60 Hz (measured over the last 20)."""
    for _, m in got:
        assert (m.header.stamp.sec, m.header.stamp.nanosec) in sent
        assert m.header.frame_id == "cam"
        assert [h.class_id for h in m.results] == [e[1] for e in expected]
        np.testing.assert_allclose([h.score for h in m.results], [e[2] for e in expected], atol=1e-5)
    window = [ts for ts, _ in got[-20:]]
    rate = (len(window) - 1) / (window[-1] - window[0])
    assert rate <= 10.0 * 1.15, rate
    assert rate >= 5.0, rate


def _assert_overlay_only_while_subscribed(ros, got: list, diag: Diag, img: np.ndarray, sent: dict) -> None:
    from rpa_common.qos import SENSOR_QOS
    from sensor_msgs.msg import Image

    overlays: list[Image] = []
    osub = ros.create_subscription(Image, "/overlay", overlays.append, SENSOR_QOS)
    assert wait_for(lambda: len(overlays) >= 3, 10.0), "no overlay while subscribed"
    ov = overlays[-1]
    assert (ov.width, ov.height, ov.encoding) == (160, 120, "bgr8")
    assert (ov.header.stamp.sec, ov.header.stamp.nanosec) in sent
    drawn = np.frombuffer(bytes(ov.data), np.uint8).reshape(120, 160, 3)
    assert not np.array_equal(drawn, img)  # the label is drawn
    ros.destroy_subscription(osub)
    # unsubscribed: overlays stop while classifications go on
    assert wait_for(lambda: ros.count_subscribers("/overlay") == 0, 5.0)
    c0 = len(got)
    assert wait_for(lambda: len(got) >= c0 + 5, 10.0)  # frames classified after the subscriber left
    n0 = diag.count  # /diagnostics comes once a second: take counters from a status sent after that
    assert wait_for(lambda: diag.count > n0, 5.0)
    o1 = diag.counter("overlays")
    assert o1 >= 3
    c1 = diag.counter("classifications")
    assert wait_for(lambda: diag.counter("classifications") >= c1 + 10, 10.0)
    assert diag.counter("overlays") == o1


def test_topic_mode_stamps_rate_cap_drops_and_overlay_only_while_subscribed(cnn, ros, reference):
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Classification

    from rpa_camera.image_codec import to_msg

    got: list[tuple[float, Classification]] = []
    sub = ros.create_subscription(Classification, "/classification", lambda m: got.append((time.monotonic(), m)),
                                  RELIABLE_QOS)
    pub = ros.create_publisher(Image, "/image_in", SENSOR_QOS)
    diag = Diag(ros)
    img = _frame(4, 160, 120)
    expected = reference.classify(img, top_k=2)
    sent: dict[tuple[int, int], int] = {}
    stop = threading.Event()

    def publish_60hz():
        i = 0
        while not stop.is_set():
            msg = to_msg(img, "bgr8", frame_id="cam")
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i, 7
            sent[(1000 + i, 7)] = i
            pub.publish(msg)
            i += 1
            stop.wait(1 / 60)

    t = threading.Thread(target=publish_60hz, daemon=True)
    t.start()
    try:
        assert wait_for(lambda: len(got) >= 25, 20.0), f"only {len(got)} classifications"
        _assert_stamped_and_capped(got, sent, expected)
        # newest-frame policy: frames that waited are dropped and counted
        assert wait_for(lambda: diag.counter("frames_dropped") > 10 and diag.counter("classifications") > 0, 10.0)
        assert diag.counter("overlays") == 0  # nobody subscribed yet
        assert all(m.header.stamp.sec >= 1000 for _, m in got)
        _assert_overlay_only_while_subscribed(ros, got, diag, img, sent)
    finally:
        stop.set()
        t.join(2)
        ros.destroy_subscription(sub)
        ros.destroy_publisher(pub)
        diag.close()


def test_topic_mode_bad_frame_is_counted_and_classification_goes_on(cnn, ros):
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Classification

    from rpa_camera.image_codec import to_msg

    got = []
    sub = ros.create_subscription(Classification, "/classification", got.append, RELIABLE_QOS)
    pub = ros.create_publisher(Image, "/image_in", SENSOR_QOS)
    diag = Diag(ros)
    try:
        assert wait_for(lambda: diag.latest is not None, 5.0)
        bad0 = diag.counter("bad_image")

        def send_bad_then_good():
            bad = to_msg(_frame(5, 32, 24), "bgr8")
            bad.encoding = "yuv422"
            pub.publish(bad)
            time.sleep(0.15)  # one frame per rate period (10 Hz), so the bad one is not replaced
            good = to_msg(_frame(5, 32, 24), "bgr8")
            good.header.stamp.sec = 4242
            pub.publish(good)
            return diag.counter("bad_image") > bad0 and any(m.header.stamp.sec == 4242 for m in got)

        assert wait_for(send_bad_then_good, 10.0, interval_s=0.2)
        assert "yuv422" in diag.value("last error", "")
    finally:
        ros.destroy_subscription(sub)
        ros.destroy_publisher(pub)
        diag.close()


def test_vision_info_is_latched_for_a_late_subscriber(cnn, ros, model_dir):
    from rpa_common.qos import LATCHED_QOS
    from vision_msgs.msg import VisionInfo

    infos = []
    sub = ros.create_subscription(VisionInfo, "/vision_info", infos.append, LATCHED_QOS)
    try:
        assert wait_for(lambda: infos, 10.0), "no latched vision_info"
        info = infos[-1]
        assert Path(info.database_location).resolve() == (model_dir / "model.json").resolve()
        assert "onnxruntime" in info.method
        assert info.database_version == 1
    finally:
        ros.destroy_subscription(sub)


# ---- a missing model ----------------------------------------------------------------------------------
def test_missing_model_starts_answers_false_reports_error_then_loads_on_param_set(ros, model_dir, reference, tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rpa_common.diagnostics import ERROR, OK

    missing = tmp_path / "nothing_here.onnx"
    name = "cnn_missing"  # its own name: its /diagnostics status must not mix with the shared node's
    with node_process("rpa_cnn", "cnn_node", args=["--ros-args", "-r", f"__node:={name}",
                                                   "-p", f"model_path:={missing}", "-p", "topic_mode:=false"]
                      ) as proc:
        client = _client(ros, f"/{name}/classify")
        diag = Diag(ros, name)
        try:
            assert client.wait_for_service(timeout_sec=START_TIMEOUT_S), "".join(proc.output_lines)
            img = _frame(6, 64, 48)
            for _ in range(2):  # it keeps answering
                resp = call_service(client, _request(img))
                assert not resp.success
                assert resp.message.startswith("no model loaded:"), resp.message
                assert "nothing_here" in resp.message
            assert wait_for(lambda: diag.latest is not None and diag.latest.level == ERROR, 10.0)
            assert diag.latest.message.startswith("no model loaded")

            setp = ros.create_client(SetParameters, f"/{name}/set_parameters")
            assert setp.wait_for_service(timeout_sec=10.0)
            req = SetParameters.Request()
            req.parameters = [Parameter(name="model_path", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value=str(model_dir / "model.onnx")))]
            res = call_service(setp, req)
            assert res.results[0].successful, res.results[0].reason
            _assert_matches(call_service(client, _request(img, top_k=2)), reference.classify(img, top_k=2))
            assert wait_for(lambda: diag.latest is not None and diag.latest.level == OK, 10.0)  # loaded now
            # the other backend: TorchScript beside it, set together with backend in one call
            req.parameters = [
                Parameter(name="backend", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                               string_value="torch")),
                Parameter(name="model_path", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                  string_value=str(model_dir / "model.ts")))]
            res = call_service(setp, req, timeout_s=30.0)
            assert all(r.successful for r in res.results)
            resp = call_service(client, _request(img, top_k=2))
            assert resp.success, resp.message
            expected = reference.classify(img, top_k=2)
            assert list(resp.class_ids) == [e[0] for e in expected]
            np.testing.assert_allclose(list(resp.scores), [e[2] for e in expected], atol=1e-4)
            bad = [Parameter(name="backend", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                  string_value="tensorflow"))]
            req.parameters = bad
            res = call_service(setp, req)
            assert not res.results[0].successful and "backend" in res.results[0].reason
            # a read-only parameter is refused with a reason, not "set" and ignored; a live one out of range too
            req.parameters = [Parameter(name="topic_mode", value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                                               bool_value=True))]
            res = call_service(setp, req)
            assert not res.results[0].successful and "read-only" in res.results[0].reason
            req.parameters = [Parameter(name="top_k", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                                          integer_value=0))]
            res = call_service(setp, req)
            assert not res.results[0].successful and "out of range" in res.results[0].reason
            assert len(call_service(client, _request(img)).class_ids) == 1  # top_k still the default, 1
            ros.destroy_client(setp)
        finally:
            diag.close()
            ros.destroy_client(client)
        assert proc.poll() is None
