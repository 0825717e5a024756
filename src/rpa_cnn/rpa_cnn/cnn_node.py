"""``cnn_node``: the CNN classifier as a ROS 2 service and a topic node.

A thin shell around :class:`rpa_cnn.infer.Classifier` (crop, preprocessing, model).

Service (always on): ``~/classify`` (rpa_interfaces/Classify; default name
``/cnn_node/classify``): an Image, an optional region of interest (width or height 0 =
the whole image) and top_k in; labels, class ids, scores, the inference latency,
``success`` and ``message`` out. A bad request answers success=false with a message.

Topic mode (``topic_mode``, default on), after ros_deep_learning's ``imagenet`` node:

- subscribes ``image_in`` (sensor_msgs/Image, sensor-data QoS);
- publishes ``classification`` (vision_msgs/Classification, reliable; header = the image's
  header; results = the top_k hypotheses, class_id = the label, score = the probability);
- publishes ``vision_info`` (vision_msgs/VisionInfo, transient local, once per loaded model:
  method = architecture and backend, database_location = the metadata JSON's path,
  database_version = how many models this node has loaded);
- publishes ``overlay`` (sensor_msgs/Image bgr8, the input with the top label drawn) only
  while it has subscribers.

Newest-frame policy: the image callback only stores the newest image; a worker thread
classifies it, at most ``rate_hz`` times a second. A frame that arrives while another is
pending replaces it and is counted as dropped, so frames never queue up.

A missing or unloadable model at start does not stop the node: it keeps serving, answers
success=false "no model loaded: ...", reports ERROR on /diagnostics, and loads the model
when ``model_path`` (or ``backend``, ``threads``, ``class_labels_path``) is set again. Setting
``model_path`` or ``class_labels_path`` to a file it cannot load is refused at
``set_parameters`` with the reason, and the loaded model goes on serving (a ``backend`` or
``threads`` change that fails to reload also leaves the loaded model serving).

Faults are counted in /diagnostics under their own key and logged (throttled) under the same
key: ``model_missing``, ``model_metadata``, ``model_unreadable``, ``model_mismatch``,
``model_backend``, ``labels_invalid`` (loading); ``too_small`` (an image or region narrower or
lower than ``min_input_px``), ``roi_outside``, ``bad_image`` (undecodable message),
``inference_failed`` (the model raised), ``no_model`` (classifying); ``model_file_changed``
(the loaded model's file was replaced or removed on disk: WARN, the loaded model keeps
serving until model_path is set again). A camera that stops is ERROR "no images for N s".
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.log import SafeLog
from rpa_common.node_main import run_node
from rpa_common.params import Param, ParamSpec
from rpa_common.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from rpa_common.workers import Worker
from sensor_msgs.msg import Image
from vision_msgs.msg import Classification, ObjectHypothesis, VisionInfo

from rpa_camera.image_codec import image_to_array, to_bgr, to_gray, to_msg
from rpa_common import names
from rpa_interfaces.srv import Classify

DESCRIPTION = ("CNN image classifier: the ~/classify service (an image and an optional region in, labels "
               "with scores out) and a topic mode image_in -> classification (vision_msgs/Classification), "
               "vision_info and overlay.")

BACKENDS = ("onnxruntime", "torch")
LATENCY_WINDOW = 300
RELOAD_PARAMS = ("model_path", "backend", "threads", "class_labels_path")
FILE_PARAMS = ("model_path", "class_labels_path")  # checked at set_parameters: refused unless the model loads

PARAMETERS = ParamSpec(
    Param("model_path", "", "the model: .onnx or .ts exported by `train`, with its metadata JSON beside it "
          "(same stem + .json, or model.json in its folder); set it to load another model", live=True),
    Param("backend", "onnxruntime", "inference backend", choices=BACKENDS, live=True),
    Param("threads", 1, "inference threads", 1, 64, live=True),
    Param("top_k", 1, "classes per result, best first (a request's top_k > 0 overrides)", 1, 1000, live=True),
    Param("class_labels_path", "", "optional text file, one label per line (in class-id order), replacing the "
          "metadata's class names", live=True),
    Param("topic_mode", True, "subscribe image_in and publish classification, vision_info and overlay"),
    Param("rate_hz", 30.0, "topic mode: most classifications per second (0 = no cap)", 0.0, 1e4, live=True),
    Param("health_no_frames_s", 3.0, "topic mode: ERROR when no image arrived for this long (s)", 0.01, 3600.0),
    Param("request_queue_depth", 1000, "~/classify requests that may wait for the node (the service's QoS "
          "depth): ROS 2's default of 10 silently loses requests in a burst; each waiting request holds its image",
          1, 100000),
    Param("min_input_px", 8, "images or regions narrower or lower than this (pixels) are refused: upscaled to the "
          "model's input they hold nothing to classify", 1, 4096, live=True),
    notes="See src/rpa_cnn/README.md and config/cnn_node.yaml.",
)


class CnnNode(Node):
    def __init__(self) -> None:
        super().__init__("cnn_node")
        self.log = SafeLog(self.get_logger)
        p = PARAMETERS.declare(self)
        self.model_path, self.backend, self.threads = str(p["model_path"]), str(p["backend"]), int(p["threads"])
        self.top_k, self.labels_path = int(p["top_k"]), str(p["class_labels_path"])
        self.topic_mode, self.rate_hz = bool(p["topic_mode"]), float(p["rate_hz"])
        self.min_input_px = int(p["min_input_px"])
        queue_depth = int(p["request_queue_depth"])
        no_frames_s = float(p["health_no_frames_s"])

        self.diag = Diagnostics(self, "cnn")
        self.classifier: Any = None
        self.labels: list[str] | None = None
        self.model_error = "no model loaded: starting"
        self.models_loaded = 0
        self._model_lock = threading.Lock()
        self._model_stat: tuple | None = None  # (inode, size, mtime) of the loaded model file
        self._file_changed = ""
        self._staged: tuple | None = None  # (load settings, classifier, labels) checked by set_parameters
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)

        self.pub_info = None
        if self.topic_mode:
            self.pub_class = self.create_publisher(Classification, names.CNN_CLASSIFICATION, RELIABLE_QOS)
            self.pub_info = self.create_publisher(VisionInfo, names.CNN_VISION_INFO, LATCHED_QOS)
            self.pub_overlay = self.create_publisher(Image, names.CNN_OVERLAY, SENSOR_QOS)
            self.diag.expect_flow("frames_received", no_frames_s, "images", level=ERROR)
        self._load_model()
        PARAMETERS.watch(self, self._params_set, self._validate)
        self.create_service(Classify, "~/classify", self._on_classify, qos_profile=service_qos(queue_depth))

        self._cond = threading.Condition()
        self._pending: Image | None = None
        self._worker: Worker | None = None
        if self.topic_mode:
            self.create_subscription(Image, names.CNN_IMAGE_IN, self._on_image, SENSOR_QOS)
            self._worker = Worker("cnn_worker", self._work, on_error=self._worker_error).start()
        steady_timer(self, 1.0, self._update_diagnostics)
        self._update_diagnostics()
        cap = f"{self.rate_hz:g} Hz cap" if self.rate_hz else "no rate cap"
        mode = f"topic mode on ({cap})" if self.topic_mode else "topic mode off"
        self.log.info(f"cnn_node: service {self.resolve_service_name('~/classify')}, {mode}; "
                      f"{self._model_summary()}", throttle=False)

    # ---- the model --------------------------------------------------------------------------
    def _settings(self, changes: dict | None = None) -> tuple[str, str, int, str]:
        """(model_path, backend, threads, class_labels_path): the current ones with ``changes`` applied."""
        c = changes or {}
        return (str(c.get("model_path", self.model_path)), str(c.get("backend", self.backend)),
                int(c.get("threads", self.threads)), str(c.get("class_labels_path", self.labels_path)))

    @staticmethod
    def _try_load(settings: tuple[str, str, int, str]) -> tuple[Any, list[str] | None]:
        """Load a model with ``settings``; a LoadError (its kind and message) when it cannot be."""
        path, backend, threads, labels_path = settings
        from rpa_cnn.infer import Classifier

        try:
            clf = Classifier.load(path, backend=backend, threads=threads)
        except UserError as exc:
            raise LoadError(getattr(exc, "kind", "") or "model_unreadable", str(exc)) from None
        except Exception as exc:  # an unreadable file can raise anything from the backends
            raise LoadError("model_unreadable", f"{path}: {type(exc).__name__}: {exc}") from None
        try:
            labels = read_labels(labels_path, len(clf.classes)) if labels_path else None
        except UserError as exc:
            raise LoadError("labels_invalid", str(exc)) from None
        return clf, labels

    def _load_model(self) -> None:
        """Load ``model_path`` (at start); on failure keep serving without a model and say why."""
        if not self.model_path:
            self._set_model(None, None, "no model loaded: parameter model_path is empty")
            return
        try:
            clf, labels = self._try_load(self._settings())
        except LoadError as exc:
            self._set_model(None, None, f"no model loaded: {exc.message}", exc.kind)
            return
        self._set_model(clf, labels, "")

    def _reload(self) -> None:
        if self.classifier is None or not self.model_path:
            self._load_model()
            return
        try:
            clf, labels = self._try_load(self._settings())
        except LoadError as exc:
            msg = f"cannot reload the model: {exc.message}; the loaded model keeps serving"
            self.diag.error(exc.kind, msg)
            self.log.error(msg, key=exc.kind)
            return
        self._set_model(clf, labels, "")

    def _validate(self, changes: dict) -> str | None:
        """set_parameters: a new ``model_path`` or ``class_labels_path`` is accepted only if the model it
        names loads (the loaded one serves on otherwise); the loaded classifier waits in ``_staged`` for
        :meth:`_params_set`. ``backend`` and ``threads`` alone are not checked here: ``ros2 param set``
        sets one parameter per call, and a backend usually changes together with its model file."""
        if not any(name in FILE_PARAMS for name in changes):
            return None
        settings = self._settings(changes)
        if not settings[0]:
            self._staged = (settings, None, None)
            return None
        try:
            clf, labels = self._try_load(settings)
        except LoadError as exc:
            keep = "the loaded model keeps serving" if self.classifier is not None else "still no model loaded"
            reason = f"cannot load the model: {exc.message} ({keep})"
            self.diag.error(exc.kind, reason)
            self.log.error(f"set_parameters refused: {reason}", key=exc.kind)
            return reason
        self._staged = (settings, clf, labels)
        return None

    def _set_model(self, clf: Any, labels: list[str] | None, error: str, kind: str = "") -> None:
        with self._model_lock:
            self.classifier, self.labels, self.model_error = clf, labels, error
            if clf is not None:
                self.models_loaded += 1
        self._model_stat, self._file_changed = (_file_stat(clf.model_path) if clf is not None else None), ""
        if clf is None:
            self.diag.error("model_load_failed", error)
            if kind:
                self.diag.count(kind)
            self.log.error(error, key=kind or "no_model")
            return
        self.log.info(f"model loaded: {self._model_summary()}", throttle=False)
        self._publish_vision_info()

    def _model_summary(self) -> str:
        clf = self.classifier
        if clf is None:
            return self.model_error
        h, w = clf.input_size
        return (f"{clf.model_path} ({clf.backend}, {self.threads} thread(s)), {len(self._classes(clf))} classes, "
                f"input {w}x{h}")

    def _classes(self, clf: Any) -> list[str]:
        return self.labels if self.labels is not None else list(clf.classes)

    def _params_set(self, changes: dict) -> None:
        """The live parameters, checked by PARAMETERS.watch; a model parameter reloads the model."""
        self.model_path = str(changes.get("model_path", self.model_path))
        self.backend = str(changes.get("backend", self.backend))
        self.threads = int(changes.get("threads", self.threads))
        self.labels_path = str(changes.get("class_labels_path", self.labels_path))
        self.top_k = int(changes.get("top_k", self.top_k))
        self.rate_hz = float(changes.get("rate_hz", self.rate_hz))
        self.min_input_px = int(changes.get("min_input_px", self.min_input_px))
        if any(name in RELOAD_PARAMS for name in changes):
            staged, self._staged = self._staged, None
            if staged is not None and staged[0] == self._settings():
                _, clf, labels = staged
                if clf is None:
                    self._set_model(None, None, "no model loaded: parameter model_path is empty")
                else:
                    self._set_model(clf, labels, "")
            else:  # backend / threads: reload; if that fails, a loaded model keeps serving
                self._reload()

    def _metadata_path(self, clf: Any) -> str:
        """The metadata JSON beside the loaded model (what vision_info names as its database)."""
        try:
            from rpa_cnn.infer import find_metadata

            return str(Path(find_metadata(Path(clf.model_path))).resolve())
        except Exception:  # the path is informative only
            return ""

    def _publish_vision_info(self) -> None:
        clf = self.classifier
        if self.pub_info is None or clf is None:
            return
        meta = getattr(clf, "metadata", {}) or {}
        info = VisionInfo()
        info.header.stamp = self.get_clock().now().to_msg()
        info.method = f"rpa_cnn {meta.get('architecture', 'cnn')} ({clf.backend})"
        info.database_location = self.labels_path or self._metadata_path(clf)
        info.database_version = int(self.models_loaded)
        self.pub_info.publish(info)

    # ---- classification (shared by the service and the topic mode) ---------------------------
    def classify_msg(self, image: Image, roi: tuple[int, int, int, int] | None, top_k: int
                     ) -> tuple[list[tuple[int, str, float]], float, np.ndarray]:
        """Decode, check and classify; return (results, latency_ms, BGR-or-mono array).

        Raises UserError (CnnError / ImageCodecError) with a readable message for bad input or no model.
        """
        with self._model_lock:
            clf, labels, error = self.classifier, self.labels, self.model_error
        if clf is None:
            raise Refused("no_model", error)
        try:
            arr = image_to_array(image)
            enc = image.encoding
            pixels = to_gray(arr, enc) if enc in ("mono8", "mono16") else to_bgr(arr, enc)
        except UserError as exc:
            raise Refused("bad_image", str(exc)) from None
        ih, iw = pixels.shape[:2]
        w, h = iw, ih
        if roi is not None:
            x, y, w, h = roi
            if x + w > iw or y + h > ih:
                raise Refused("roi_outside", f"roi x={x} y={y} {w}x{h} is outside the {iw}x{ih} image")
        m = self.min_input_px
        if w < m or h < m:
            what = "region" if roi is not None else "image"
            mh, mw = clf.input_size
            raise Refused("too_small", f"{what} {w}x{h} is smaller than min_input_px {m} (the model's input is "
                                       f"{mw}x{mh}): nothing to classify")
        k = max(1, min(int(top_k), len(clf.classes)))
        t0 = time.perf_counter()
        try:
            results = clf.classify(pixels, roi=roi, top_k=k)
        except UserError as exc:
            raise Refused("bad_image", str(exc)) from None
        except Exception as exc:  # the model itself failed: say so, keep serving
            lines = str(exc).strip().splitlines()
            raise Refused("inference_failed", f"inference failed: {type(exc).__name__}: "
                                              f"{lines[-1][:300] if lines else ''}") from None
        latency_ms = (time.perf_counter() - t0) * 1e3
        if labels is not None:
            results = [(int(i), labels[int(i)], float(p)) for i, _, p in results]
        return results, latency_ms, pixels

    def _on_classify(self, req: Classify.Request, resp: Classify.Response) -> Classify.Response:
        self.diag.count("requests")
        roi = None
        if req.roi.width > 0 and req.roi.height > 0:
            roi = (int(req.roi.x_offset), int(req.roi.y_offset), int(req.roi.width), int(req.roi.height))
        try:
            results, latency_ms, _ = self.classify_msg(req.image, roi, req.top_k or self.top_k)
        except UserError as exc:
            kind = getattr(exc, "kind", "bad_request")
            resp.success, resp.message = False, str(exc)
            self.diag.count("requests_failed")
            self.diag.error(kind, str(exc))
            self.log.warning(f"classify refused: {exc}", key=f"classify_{kind}")
            return resp
        except Exception as exc:  # a bug must not take the service down; answer and say it
            resp.success, resp.message = False, f"internal error: {type(exc).__name__}: {exc}"
            self.diag.error("internal_error", resp.message)
            self.log.error(f"classify failed: {resp.message}", key="internal_error")
            return resp
        self._latencies.append(latency_ms)
        resp.success = True
        resp.labels = [r[1] for r in results]
        resp.class_ids = [int(r[0]) for r in results]
        resp.scores = [float(r[2]) for r in results]
        resp.latency_ms = float(latency_ms)
        best = results[0]
        resp.message = f"{best[1]} {best[2]:.3f} in {latency_ms:.2f} ms"
        return resp

    # ---- topic mode -----------------------------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        with self._cond:
            if self._pending is not None:
                self.diag.count("frames_dropped")
            self._pending = msg
            self._cond.notify()
        self.diag.count("frames_received")

    def _work(self, stop: threading.Event) -> None:
        next_t = 0.0
        while not stop.is_set():
            with self._cond:
                while not stop.is_set() and (self._pending is None or time.monotonic() < next_t):
                    wait = 0.5 if self._pending is None else max(0.0, next_t - time.monotonic())
                    self._cond.wait(min(wait, 0.5))
                if stop.is_set():
                    return
                msg, self._pending = self._pending, None
            if self.rate_hz > 0:  # the cap: classifications start at least 1 / rate_hz apart
                next_t = time.monotonic() + 1.0 / self.rate_hz
            self._process(msg)

    def _process(self, msg: Image) -> None:
        try:
            results, latency_ms, pixels = self.classify_msg(msg, None, self.top_k)
        except UserError as exc:
            key = getattr(exc, "kind", "bad_image")
            self.diag.error(key, str(exc))
            self.log.warning(f"frame refused: {exc}", key=f"frame_{key}")
            return
        self._latencies.append(latency_ms)
        out = Classification()
        out.header = msg.header
        out.results = [ObjectHypothesis(class_id=label, score=float(p)) for _, label, p in results]
        self.pub_class.publish(out)
        self.diag.count("classifications")
        if self.pub_overlay.get_subscription_count() > 0:
            self.pub_overlay.publish(overlay_msg(pixels, results[0], msg))
            self.diag.count("overlays")

    def _worker_error(self, exc: BaseException, restarts: int) -> None:
        text = f"{type(exc).__name__}: {exc}"
        self.diag.error("internal_error", text)
        self.log.error(f"classification worker failed (restart {restarts + 1}): {text}", key="worker_error")

    # ---- health ---------------------------------------------------------------------------------
    def _update_diagnostics(self) -> None:
        d = self.diag
        if self._latencies:
            lat = np.asarray(self._latencies)
            d.set("inference_median_ms", float(np.median(lat)))
            d.set("inference_p95_ms", float(np.percentile(lat, 95)))
        d.set("model", self._model_summary())
        if self.topic_mode:
            d.set("classification_rate_hz", float(d.rates.get("classifications", 0.0)))
        self._check_model_file()
        if self.classifier is None:
            d.status(ERROR, self.model_error)
        elif self._file_changed:
            d.status(WARN, self._file_changed)
        elif self.topic_mode and not d.counters.get("classifications", 0):
            d.status(WARN, "model loaded; no frame classified yet")
        else:
            d.status(OK, f"{len(self._classes(self.classifier))} classes, {self.classifier.backend}")

    def _check_model_file(self) -> None:
        """Count and report once when the loaded model's file is replaced or removed on disk: the model in
        memory keeps serving; setting model_path (again) loads the file as it is now."""
        clf = self.classifier
        if clf is None or self._file_changed or self._model_stat is None:
            return
        now = _file_stat(clf.model_path)
        if now == self._model_stat:
            return
        what = "removed" if now is None else "replaced"
        self._file_changed = (f"model file {clf.model_path} was {what} on disk after it was loaded; the loaded "
                              f"model keeps serving (set model_path to load the file as it is now)")
        self.diag.error("model_file_changed", self._file_changed)
        self.log.warning(self._file_changed, key="model_file_changed")

    def close(self) -> None:
        if self._worker is not None:
            self._worker.stop_event.set()
            with self._cond:
                self._cond.notify_all()
            self._worker.stop()


# ---- helpers ----------------------------------------------------------------------------------------
class Refused(UserError):
    """A request or frame that cannot be classified; ``kind`` is its diagnostics counter and throttle key."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class LoadError(Exception):
    """A model that cannot be loaded: ``kind`` (counter and throttle key) and ``message``."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind, self.message = kind, message


def service_qos(depth: int) -> Any:
    """The services' default QoS (reliable, volatile) with a deeper request queue."""
    from rclpy.qos import QoSProfile, qos_profile_services_default

    q = QoSProfile(depth=depth)
    q.reliability, q.durability = qos_profile_services_default.reliability, qos_profile_services_default.durability
    q.history = qos_profile_services_default.history
    return q


def _file_stat(path: Any) -> tuple | None:
    """(device, inode, size, mtime in ns) of ``path``, or None when it is gone."""
    try:
        st = Path(path).stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def read_labels(path: str, num_classes: int) -> list[str]:
    """Labels from a text file, one per line (blank lines and '#' comments skipped)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(f"class_labels_path {path}: {exc.strerror or exc}") from None
    labels = [s.strip() for s in text.splitlines() if s.strip() and not s.lstrip().startswith("#")]
    if len(labels) != num_classes:
        raise UserError(f"class_labels_path {path} has {len(labels)} labels; the model has {num_classes} classes")
    return labels


def overlay_msg(pixels: np.ndarray, best: tuple[int, str, float], src: Image) -> Image:
    """The input (as bgr8) with the top label and its score drawn in the top-left corner."""
    import cv2

    img = cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR) if pixels.ndim == 2 else pixels.copy()
    text = f"{best[1]} {best[2] * 100:.0f}%"
    scale = max(0.4, min(img.shape[1], img.shape[0]) / 400.0)
    thick = max(1, round(scale * 2))
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    cv2.rectangle(img, (0, 0), (tw + 8, th + base + 8), (0, 0, 0), -1)
    cv2.putText(img, text, (4, th + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)
    out = to_msg(img, "bgr8")
    out.header = src.header
    return out


def main(argv=None) -> int:
    return run_node(CnnNode, DESCRIPTION, argv, PARAMETERS.help())


if __name__ == "__main__":
    raise SystemExit(main())
