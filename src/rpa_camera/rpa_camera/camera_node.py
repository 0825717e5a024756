"""``camera_node``: camera ingest. A thin ROS shell around :mod:`rpa_camera.camera_sources`.

Publishes (relative names; images and camera_info reliable, volatile, keep last 5 as REP-2003 has a
driver publish, ``rpa_common.qos.DRIVER_QOS``: a default-QoS subscriber such as RViz receives them,
and the suite's consumers subscribe best effort):

- ``camera/image_raw`` (sensor_msgs/Image): stamp = capture time, frame_id = ``frame_id``;
- ``camera/camera_info`` (sensor_msgs/CameraInfo): same header, from ``camera_info_url``
  (a camera_calibration_parsers YAML), or in sim mode the simulated camera's true model;
  without either, an uncalibrated CameraInfo (size only, K = 0) as camera drivers do;
- ``camera/image_raw/compressed`` (sensor_msgs/CompressedImage): the same frame as JPEG
  (``jpeg_quality``, live), ``format`` as image_transport's compressed plugin writes it
  (``"bgr8; jpeg compressed bgr8"``); encoded only while the topic has subscribers (the
  ``jpeg frames`` counter in /diagnostics counts the encodings);
- sim mode only: ``camera/ground_truth/target_pose`` (geometry_msgs/PoseStamped, reliable):
  the TARGET frame's pose expressed in the camera optical frame, same stamp and frame_id as
  the image; the motion-capture reference for the VPS;
- sim mode with ``sim_timing:=sim_time`` only: ``/clock`` (rosgraph_msgs/Clock), the sim clock;
- ``source:=bag://PATH`` (a replay): the bag's images with their original stamps, its camera_info,
  its ground truth (when recorded) and ``/clock`` from the stamps
  (:mod:`rpa_camera.camera_sources.bag`);
- ``/diagnostics``: fps, frames, drops, reconnects, read failures, published unmatched, last error.
  Health follows the frames: no frame for ``stall_timeout_s`` (at least three frame periods)
  is ERROR, whatever the source says about its connection.

A capture thread reads and publishes, so the executor (diagnostics, parameter services)
is never blocked by a camera, a stream or the renderer. It runs supervised
(:class:`rpa_common.workers.Worker`): an exception is logged once with its reason, counted
(``capture thread errors``) and the thread restarted with back-off; a source that cannot
deliver any more (its own thread gave up, a folder with no readable image left) after
``capture_max_restarts`` restarts makes the node exit 1, so that a supervisor respawns it.
All logging goes through :class:`rpa_common.log.SafeLog`, which never raises (rclpy's
logger raises when one call site logs at two severities: that killed the threads).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.log import SafeLog
from rpa_common.node_main import NodeFailed, run_node
from rpa_common.package_url import PackageNotFound, is_package_url, resolve_package_url
from rpa_common.params import Param, ParamSpec
from rpa_common.qos import DRIVER_QOS, RELIABLE_QOS
from rpa_common.stamps import sec_nanosec
from rpa_common.workers import Worker
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.camera_sources import (
    EndOfStream,
    Frame,
    SourceConfig,
    load_source,
    open_source,
    registered_sources,
    source_kind,
)
from rpa_camera.errors import CameraError, CameraInfoError, CameraSourceError
from rpa_camera.image_codec import ENCODINGS, to_compressed_msg, to_msg
from rpa_common import names

DESCRIPTION = ("Camera ingest: publishes camera/image_raw and camera/camera_info from a V4L2 device, "
               "a video file, a network stream, an image folder or the simulated camera (source:=sim).")

# The node's own parameters; a registered source (rpa_camera.camera_sources.registry) adds its own, e.g.
# source:=sim (rpa_sim) the board_*, sim_*, target_type and charuco_* parameters of the simulated camera.
BASE_PARAMETERS: tuple[Param, ...] = (
    Param("source", "sim", "sim (where rpa_sim is installed) or another registered source, a V4L2 device "
          "(index or /dev/videoN), a stream URL (rtsp://, http(s)://), a video file, an image folder or a "
          "recorded bag (bag://PATH[?topic=NAME], original stamps, /clock)"),
    Param("fps", 30.0, "frame rate (Hz); 0 = the source's own rate (file header, device, stream, a bag's stamps)",
          0.0, 1000.0),
    Param("width", 0, "output width (px), 0 = native (one of width, height 0 keeps the aspect ratio)", 0, 16384),
    Param("height", 0, "output height (px), 0 = native", 0, 16384),
    Param("encoding", "bgr8", "output encoding", choices=tuple(ENCODINGS)),
    Param("frame_id", names.CAMERA_FRAME, "frame_id of image and camera_info "
          "(an optical frame: z forward, x right, y down)"),
    Param("camera_info_url", "", "camera_info YAML (camera_calibration_parsers format): /path, file:///path "
          "or package://pkg/path; empty: sim model or uncalibrated"),
    Param("loop", True, "restart a video file or image folder at its end"),
    Param("reconnect_initial_s", 0.5, "first re-open delay of a lost stream/device (s)", 0.01, 60.0),
    Param("reconnect_max_s", 10.0, "longest re-open delay (s)", 0.01, 600.0),
    Param("stream_timeout_s", 5.0, "stream open/read timeout (s)", 0.1, 120.0),
    Param("wait_for_subscribers", 0, "wait until this many subscribers matched the image topics "
          "(camera/image_raw and camera/image_raw/compressed together) before the first frame (for a file or "
          "folder played once: no frame lost to discovery); 0: do not wait",
          0, 10000),
    Param("wait_for_subscribers_timeout_s", 0.0, "start anyway after waiting this long for subscribers (s); "
          "0: wait as long as it takes", 0.0, 86400.0),
    Param("stall_timeout_s", 2.0, "no frame for this long turns /diagnostics ERROR (s); at least three frame "
          "periods", 0.05, 3600.0, live=True),
    Param("jpeg_quality", 80, "JPEG quality of camera/image_raw/compressed (encoded only while it has "
          "subscribers)", 1, 100, live=True),
    Param("capture_max_restarts", 5, "restarts of a failing capture before the node exits 1 (so a supervisor "
          "respawns it)", 0, 1000),
)
NOTES = "Registered sources (source:=sim: rpa_sim's simulated camera): see src/rpa_camera/docs/camera_node.md."


def loadable_sources() -> dict[str, type]:
    """``{name: class}`` of the registered sources that load (one that does not says why when it is chosen)."""
    out = {}
    try:
        registered = registered_sources()
    except CameraSourceError:
        return out  # a bad registration: said in one line when a source is chosen (source_kind)
    for name, reg in registered.items():
        try:
            out[name] = load_source(reg)
        except CameraSourceError:
            continue
    return out


def parameters(sources: dict[str, type] | None = None) -> ParamSpec:
    """The parameter table: the node's own and those of the registered ``sources`` (default: every one that
    loads, :func:`loadable_sources`)."""
    sources = loadable_sources() if sources is None else sources
    extra = [e for name in sorted(sources) for e in getattr(sources[name], "PARAMETERS", ())]
    return ParamSpec(*BASE_PARAMETERS, *extra, notes=NOTES)


def source_options(kind: str, cls: type, values: dict) -> dict:
    """The keyword arguments of a registered source from the node's parameter values: its own parameters,
    ``<kind>_*`` without the prefix, the others as they are."""
    return {q.name.removeprefix(f"{kind}_"): values[q.name]
            for q in getattr(cls, "PARAMETERS", ()) if isinstance(q, Param)}


def _stamp(ns: int) -> Time:
    sec, nanosec = sec_nanosec(ns)
    return Time(sec=sec, nanosec=nanosec)


def resolve_camera_info_url(url: str) -> Path | None:
    """``/path``, ``file:///path`` or ``package://pkg/rel/path`` -> a path (None for "")."""
    url = url.strip()
    if not url:
        return None
    if is_package_url(url):
        try:
            return resolve_package_url(url)
        except PackageNotFound as exc:
            raise CameraInfoError(f"camera_info_url {url}: {exc}") from None
    if url.startswith("file://"):
        return Path(url.removeprefix("file://"))
    if "://" in url:
        raise CameraInfoError(f"camera_info_url {url}: only file://, package:// and plain paths are supported")
    return Path(url).expanduser()


class CameraNode(Node):
    def __init__(self) -> None:
        super().__init__("camera_node")
        sources = loadable_sources()
        self.params = parameters(sources)
        p = self.params.declare(self)
        self.source_name = str(p["source"])
        fps, width, height, encoding = float(p["fps"]), int(p["width"]), int(p["height"]), str(p["encoding"])
        self.frame_id = str(p["frame_id"])
        info_url, loop = str(p["camera_info_url"]), bool(p["loop"])
        r0, r1, timeout = p["reconnect_initial_s"], p["reconnect_max_s"], p["stream_timeout_s"]
        self.wait_subscribers = int(p["wait_for_subscribers"])
        self.wait_timeout_s = float(p["wait_for_subscribers_timeout_s"])
        stall_s, max_restarts = float(p["stall_timeout_s"]), int(p["capture_max_restarts"])
        self.jpeg_quality = int(p["jpeg_quality"])

        self.kind = source_kind(self.source_name)
        plugin = sources.get(self.kind)
        self.registered = plugin is not None
        self.cfg = SourceConfig(self.source_name, fps, width, height, encoding, loop, r0, r1, timeout,
                                source_options(self.kind, plugin, p) if plugin is not None else {})
        path = resolve_camera_info_url(info_url)
        self.info_model: CameraModel | None = CameraModel.load(path) if path is not None else None
        self.info_from = str(path) if path is not None else ""

        self.log = SafeLog(self.get_logger)
        self.diag = Diagnostics(self, "camera", hardware_id=self.source_name)
        if getattr(plugin, "opencv_threads", 0):
            import cv2

            cv2.setNumThreads(plugin.opencv_threads)  # the sim: the renderer on one core, the other left free
        self.source = open_source(self.cfg, on_event=self._on_event)
        if self.info_model is None and self.source.camera_model() is not None:
            self.info_model = self.source.camera_model()
            self.info_from = getattr(self.source, "camera_model_from", "the source's own camera model")
        self._info_checked = False

        self._create_publishers()
        self._list_diagnostics(fps, encoding)
        self._last_stats = self.source.snapshot()
        self._rate_frames = 0
        self._rate_t = time.monotonic()
        self.finished = ""
        self.failed = ""
        self.waiting = self.wait_subscribers > 0
        self._waited = False
        period = 1.0 / (fps if fps > 0 else (getattr(self.source, "fps", 0.0) or 1e9))
        render = getattr(getattr(self.source, "render_timing", None), "p90_s", 0.0)
        self._stall_floor_s = max(3.0 * period, 3.0 * render)
        self._set_stall_timeout(stall_s)
        self.params.watch(self, self._on_parameters)
        self._stop = threading.Event()
        steady_timer(self, 1.0, self._update_diagnostics)
        steady_timer(self, 0.1, self._check_failed)
        self._worker = Worker("camera-capture", self._capture_loop, on_error=self._on_capture_error,
                              on_give_up=self._on_capture_give_up, backoff_s=0.2, max_backoff_s=2.0,
                              max_restarts=max_restarts, stop=self._stop)
        self._worker.start()
        self.log.info(f"camera_node: {self.source.description} -> camera/image_raw ({self._size_and_rate(fps)}, "
                      f"{encoding}), camera_info from {self.info_from or 'nothing (uncalibrated)'}", throttle=False)

    def _size_and_rate(self, fps: float) -> str:
        """``1280x720, 30 fps`` as published: the output size where the source knows its native one
        (a bag, before the first frame), and the source's own rate when ``fps`` is 0."""
        native = self.source.native_size
        w, h = self.source.output.target_size(*native) if native else (self.cfg.width, self.cfg.height)
        size = f"{w or 'native'}x{h or 'native'}"
        rate = fps or float(getattr(self.source, "fps", 0.0) or 0.0)
        if not rate:
            return f"{size}, as fast as the source delivers"
        return f"{size}, {rate:.4g} fps" + ("" if fps else " (the source's)")

    def _create_publishers(self) -> None:
        """camera/image_raw, its JPEG and camera/camera_info (REP-2003: a driver publishes reliable);
        in sim mode the ground truth, and /clock with sim time."""
        self.image_pub = self.create_publisher(Image, names.CAMERA_IMAGE, DRIVER_QOS)
        self.jpeg_pub = self.create_publisher(CompressedImage, names.CAMERA_IMAGE_COMPRESSED,
                                               DRIVER_QOS)
        self.info_pub = self.create_publisher(CameraInfo, names.CAMERA_INFO, DRIVER_QOS)
        self.gt_pub = None
        self.clock_pub = None
        if getattr(self.source, "has_ground_truth", False):  # the sim's truth; a bag replays its own
            from geometry_msgs.msg import PoseStamped

            self._PoseStamped = PoseStamped
            self.gt_pub = self.create_publisher(PoseStamped, names.CAMERA_GROUND_TRUTH, RELIABLE_QOS)
        if getattr(self.source, "timing", "") == "sim_time":  # the sim on sim_time, a bag: their own clock
            from rosgraph_msgs.msg import Clock

            self._Clock = Clock
            self.clock_pub = self.create_publisher(Clock, names.CLOCK, RELIABLE_QOS)

    def _list_diagnostics(self, fps: float, encoding: str) -> None:
        """The counters (listed from the start, not only once they happen) and the fixed values."""
        for key in ("frames", "captured", "drops", "reconnects", "read failures", "published unmatched",
                    "jpeg frames", "capture errors", "capture thread errors"):
            self.diag.count(key, 0)
        self.diag.set("source", self.source.description)
        self.diag.set("fps target", fps if fps > 0 else getattr(self.source, "fps", 0.0))
        self.diag.set("encoding", encoding)
        self.diag.set("camera_info", self.info_from or "none (uncalibrated)")
        if self.registered and hasattr(self.source, "timing"):
            self.diag.set(f"{self.kind} timing", self.source.timing)  # "sim timing": realtime or sim_time

    def _set_stall_timeout(self, stall_s: float) -> None:
        self.stall_s = max(float(stall_s), self._stall_floor_s)
        self.diag.set("stall timeout s", self.stall_s)
        if not self.waiting:
            self.diag.expect_flow("frames", self.stall_s, "frames")

    def _on_parameters(self, changes: dict) -> None:
        """The live parameters (checked by self.params.watch): stall_timeout_s, jpeg_quality, and those a
        registered source declares live (e.g. the sim's sim_lens_covered)."""
        if "jpeg_quality" in changes:
            self.jpeg_quality = int(changes["jpeg_quality"])
            self.log.info(f"jpeg_quality: now {self.jpeg_quality}", throttle=False)
        if "stall_timeout_s" in changes:
            self._set_stall_timeout(changes["stall_timeout_s"])
            self.log.info(f"stall_timeout_s: now {self.stall_s:g} s", throttle=False)
        # a registered source's own live parameters go to its set_live(name without the prefix, value)
        live = {q.name for q in getattr(type(self.source), "PARAMETERS", ()) if isinstance(q, Param) and q.live}
        for name in sorted(live & set(changes)):
            self.source.set_live(name.removeprefix(f"{self.kind}_"), changes[name])
            self.log.info(f"{name}: now {changes[name]}", throttle=False)

    # ---- capture thread ----------------------------------------------------------------------
    MAX_CONSECUTIVE_ERRORS = 50
    """Captures failing in a row (each logged and counted) before the capture loop is restarted."""

    def _capture_loop(self, stop: threading.Event) -> None:
        """Read and publish until ``stop``; runs under a :class:`Worker` that restarts it after an
        exception. A per-frame failure (an odd frame, a codec error) is counted and skipped here."""
        if not self._waited:
            self._wait_for_subscribers(stop)
            self._waited = True
        failures = 0
        while not stop.is_set():
            try:
                frame = self.source.next_frame(0.5)
            except EndOfStream as exc:
                if not stop.is_set():
                    self.finished = str(exc)
                    self.diag.stop_expecting("frames")
                    self.log.info(f"{exc}; no more frames (set loop:=true to repeat)", throttle=False)
                return
            except CameraSourceError as exc:
                if stop.is_set():
                    return
                if self.source.snapshot().failed:  # the source's own thread gave up: nothing to retry
                    self._fail(str(exc))
                    return
                raise  # the worker logs it, counts it and retries with back-off, then fails the node
            except Exception as exc:  # a bug or an odd frame: keep the node alive and say so
                failures += 1
                self._capture_failed(exc, failures)
                stop.wait(0.1)
                continue
            failures = 0
            if frame is not None and not stop.is_set() and not self._publish_counted(frame, stop):
                return

    def _capture_failed(self, exc: Exception, failures: int) -> None:
        """Count and log a failed capture; after MAX_CONSECUTIVE_ERRORS in a row, raise (a restart)."""
        self.diag.error("capture errors", f"{type(exc).__name__}: {exc}")
        self.log.error(f"capture failed: {type(exc).__name__}: {exc}")
        if failures >= self.MAX_CONSECUTIVE_ERRORS:
            raise CameraSourceError(f"{failures} captures in a row failed, the last with "
                                    f"{type(exc).__name__}: {exc}") from exc

    def _publish_counted(self, frame: Frame, stop: threading.Event) -> bool:
        """Publish ``frame``; a failure is logged and counted, never fatal to the thread. False when
        it failed because the node is stopping (the loop ends)."""
        try:
            self.publish_frame(frame)
        except CameraError as exc:
            self.diag.error("publish errors", str(exc))
            self.log.warning(f"frame not published: {exc}")
        except Exception as exc:  # e.g. the context going down: counted, never fatal to the thread
            if self._stopping(stop):  # Ctrl-C: rclpy shut the context down before close() set stop
                return False
            self.diag.error("publish errors", f"{type(exc).__name__}: {exc}")
            self.log.error(f"frame not published: {type(exc).__name__}: {exc}")
        return True

    def _image_subscribers(self) -> int:
        """Subscribers matched on the image topics: camera/image_raw and camera/image_raw/compressed."""
        return self.image_pub.get_subscription_count() + self.jpeg_pub.get_subscription_count()

    def _wait_for_subscribers(self, stop: threading.Event) -> None:
        """Hold the first frame until ``wait_for_subscribers`` subscribers matched the image topics the
        camera offers, raw or compressed (or ``wait_for_subscribers_timeout_s`` passed)."""
        n = self.wait_subscribers
        if n <= 0:
            return
        t0 = time.monotonic()
        self.log.info(f"waiting for {n} subscriber(s) on {self.image_pub.topic_name} or "
                      f"{self.jpeg_pub.topic_name} before the first frame"
                      + (f" (at most {self.wait_timeout_s:g} s)" if self.wait_timeout_s else ""), throttle=False)
        while not stop.is_set():
            have = self._image_subscribers()
            waited = time.monotonic() - t0
            if have >= n:
                self.log.info(f"{have} subscriber(s) matched after {waited:.1f} s: publishing", throttle=False)
                break
            if self.wait_timeout_s and waited >= self.wait_timeout_s:
                self.log.warning(f"only {have} of {n} subscriber(s) matched after {waited:.1f} s "
                                 "(wait_for_subscribers_timeout_s): publishing anyway", throttle=False)
                break
            stop.wait(0.05)
        self.waiting = False
        self.diag.expect_flow("frames", self.stall_s, "frames")

    def _stopping(self, stop: threading.Event) -> bool:
        """Shutting down: ``close()`` asked, or rclpy's SIGINT handler already shut the context down."""
        return stop.is_set() or not self.context.ok()

    def _on_capture_error(self, exc: BaseException, restarts: int) -> None:
        if self._stopping(self._stop):
            return  # an rcl call that met the context going away: shutting down, not an error
        reason = f"{type(exc).__name__}: {exc}"
        self.diag.error("capture thread errors", reason)
        self.log.error(f"capture thread failed ({reason}); restarting it (restart {restarts + 1})")

    def _on_capture_give_up(self, exc: BaseException) -> None:
        self._fail(f"{type(exc).__name__}: {exc} (after {self._worker.restarts} restarts)")

    def _fail(self, reason: str) -> None:
        self.failed = reason
        self.log.error(f"capture stopped: {reason}; exiting so that the node is respawned", throttle=False)

    def _check_failed(self) -> None:
        """Timer: a capture that cannot go on ends the node with exit code 1 (respawn acts)."""
        if self.failed and not self._stop.is_set():
            self.diag.status(ERROR, f"capture stopped: {self.failed}")
            self.diag.publish()
            raise NodeFailed(f"capture stopped: {self.failed}")

    def publish_frame(self, frame: Frame) -> None:
        stamp = _stamp(frame.stamp_ns)
        img = to_msg(frame.image, frame.encoding, stamp, self.frame_id)
        info = self._camera_info(img.width, img.height)
        info.header = img.header
        if self.clock_pub is not None:
            self.clock_pub.publish(self._Clock(clock=stamp))
        if self._image_subscribers() == 0:
            self.diag.count("published unmatched")  # nobody could receive it: not a drop, but lost
        self.image_pub.publish(img)
        self.info_pub.publish(info)
        if self.jpeg_pub.get_subscription_count() > 0:  # nobody listening: no encoding cost
            self.jpeg_pub.publish(to_compressed_msg(frame.image, frame.encoding, self.jpeg_quality, img.header))
            self.diag.count("jpeg frames")
        gt = frame.ground_truth
        if self.gt_pub is not None and gt is not None:
            self.gt_pub.publish(self._pose_msg(gt, img.header))
        self.diag.count("frames")
        self._rate_frames += 1

    def _camera_info(self, width: int, height: int) -> CameraInfo:
        if not self._info_checked:
            self._info_checked = True
            self._check_info_size(width, height)
        msg = CameraInfo()
        if self.info_model is not None:
            self.info_model.fill_msg(msg)
        else:
            msg.width, msg.height = width, height
        return msg

    def _check_info_size(self, width: int, height: int) -> None:
        m = self.info_model
        if m is None:
            self.log.warning("no camera_info_url: publishing an uncalibrated CameraInfo (K = 0)", throttle=False)
            return
        if (m.width, m.height) == (width, height):
            return
        if abs(m.width / m.height - width / height) < 0.01:
            self.info_model = m.scaled(width, height)
            self.log.info(f"camera_info is for {m.width}x{m.height}: scaled to the {width}x{height} output",
                          throttle=False)
        else:
            msg = (f"camera_info is for {m.width}x{m.height} but the images are {width}x{height} (another aspect "
                   "ratio): calibrate at this size; publishing it unchanged")
            self.diag.error("camera_info mismatch", msg)
            self.log.warning(msg, throttle=False)

    def _pose_msg(self, gt: object, header: object) -> object:
        """PoseStamped of the TARGET frame in the camera optical frame (``T_target_in_cam``)."""
        pose = gt.T_target_in_cam
        q = pose.to_quaternion()
        msg = self._PoseStamped()
        msg.header = header
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(v) for v in pose.t)
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        return msg

    # ---- events and diagnostics ---------------------------------------------------------------
    def _on_event(self, level: str, message: str) -> None:
        """A source's event, from any thread: throttled per kind of message, never raises."""
        if level != "debug":
            self.log.log(level, message)

    def _update_diagnostics(self) -> None:
        s = self.source.snapshot()
        last = self._last_stats
        for key in ("captured", "drops", "late", "read_failures", "reconnects", "reconnect_attempts", "loops",
                    "thread_errors"):
            delta = getattr(s, key) - getattr(last, key)
            if delta:
                self.diag.count(key.replace("_", " "), delta)
        self._last_stats = s
        now = time.monotonic()
        fps = self._rate_frames / max(now - self._rate_t, 1e-9)
        self._rate_frames, self._rate_t = 0, now
        self.diag.set("fps", fps)
        self.diag.set("connected", s.connected)
        if s.header_frames:
            self.diag.set("header frames", s.header_frames)
            self.diag.set("frames read in pass", s.frames_read_in_pass)
        for k, v in s.extra.items():
            self.diag.set(k, v)
        if s.last_error:
            self.diag.last_error = s.last_error
        if self.failed:
            self.diag.status(ERROR, f"capture stopped: {self.failed}")
        elif self.waiting:
            self.diag.status(WARN, f"waiting for {self.wait_subscribers} subscriber(s) on the image topics "
                                   f"({self._image_subscribers()} matched)")
        elif self.finished:
            self.diag.status(WARN, f"finished: {self.finished}")
        elif not s.connected:
            self.diag.status(WARN, f"{self.source.description} not connected; re-opening with back-off")
        elif s.extra.get("behind", 0.0):
            self.diag.status(WARN, str(getattr(self.source, "timing_message", "") or "rendering cannot keep up"))
        elif s.frames == 0:
            self.diag.status(WARN, "no frame yet")
        else:
            self.diag.status(OK, f"{fps:.1f} fps")

    def close(self) -> None:
        self._stop.set()
        self.source.close()
        self._worker.stop(5.0)


def main(argv: list[str] | None = None) -> int:
    return run_node(CameraNode, DESCRIPTION, argv, parameters_help=parameters().help())


if __name__ == "__main__":
    raise SystemExit(main())
