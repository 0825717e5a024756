"""A recorded flight as a camera: ``bag://PATH`` plays a rosbag2 bag's images back.

The images of one ``sensor_msgs/msg/Image`` topic (``camera/image_raw`` where the bag has several;
``bag://PATH?topic=/uav1/camera/image_raw`` picks one), or where the bag has none, of one
``sensor_msgs/msg/CompressedImage`` topic (``camera/image_raw/compressed``: JPEG or PNG, decoded with
OpenCV; what ``./rpa sim --bag`` records), come out with their **original header stamps**, so
that a new VPS run on them can be compared frame by frame with the recorded one
(``analyze_flight NEW --compare OLD``). The camera_info recorded beside them (the sibling
``camera_info`` topic) is the source's camera model, and a recorded ground truth (the sibling
``ground_truth/target_pose``) rides along with its frame, as the simulated camera's does.

Pacing: ``fps`` 0 follows the recorded stamps (the flight's own rhythm, measured from the first
frame); ``fps`` > 0 plays at that rate whatever the recording's (slower than the VPS runs gives it
every frame, as the VPS keeps only the newest). Like the simulated camera on ``sim_time``, the
source runs on the bag's clock (:attr:`timing` ``sim_time``): camera_node publishes ``/clock``
with the stamps, for consumers with ``use_sim_time``. A bag is played once (``loop`` does not
apply: its stamps cannot repeat); its end is :class:`EndOfStream`.

No ROS here: the bag is read with ``rosbags``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.stamps import header_stamp_ns

from rpa_camera.camera_model import CameraModel
from rpa_camera.camera_sources.base import CameraSource, EndOfStream, EventSink, Frame, OutputFormat, Pacer
from rpa_camera.errors import CameraSourceError, ImageCodecError
from rpa_camera.image_codec import convert, image_to_array
from rpa_common import names

SCHEME = "bag://"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"
POSE = "geometry_msgs/msg/PoseStamped"
_NATIVE = ("mono8", "mono16", "bgr8", "bgra8")  # what OutputFormat.apply takes as it is


@dataclass
class RecordedTruth:
    """A recorded ground truth, in the shape of :class:`rpa_sim.render.SimFrame`'s."""

    T_target_in_cam: Pose


def parse_bag_url(source: str) -> tuple[Path, str]:
    """``bag://PATH[?topic=NAME]`` -> (bag folder, image topic or "")."""
    rest = source.strip().removeprefix(SCHEME)
    path, _, query = rest.partition("?")
    topic = parse_qs(query).get("topic", [""])[0] if query else ""
    if not path:
        raise CameraSourceError(f"{source!r}: give the bag folder, as bag:///path/to/bag")
    return Path(path).expanduser(), topic


class BagSource(CameraSource):
    kind = "bag"

    def __init__(self, path: str | Path, fps: float = 0.0, topic: str = "", output: OutputFormat | None = None,
                 on_event: EventSink | None = None) -> None:
        super().__init__(output, on_event)
        self.path = Path(path)
        if not self.path.is_dir():
            raise CameraSourceError(f"bag not found: {self.path}" if not self.path.exists()
                                    else f"{self.path} is not a bag folder (a rosbag2 bag is a folder)")
        if fps < 0:
            raise CameraSourceError(f"bag: fps must be >= 0 (0: the recorded stamps), got {fps:g}")
        self.requested_fps = float(fps)
        self.timing = "sim_time"
        self.timing_message = ""
        self._reader: Any = None
        self._messages: Iterator[tuple[Any, int, bytes]] | None = None
        self._model: CameraModel | None = None
        self._truth: dict[int, Pose] = {}
        self._pacer = Pacer(fps) if fps > 0 else None
        self._first: tuple[int, float] | None = None  # (stamp ns, monotonic s) of the first frame
        self._index = 0
        self._open_reader(topic)

    @property
    def description(self) -> str:
        rate = f"{self.requested_fps:g} fps" if self.requested_fps else "at the recorded stamps"
        return f"bag {self.path.name} ({self.topic}, {self.frames_in_bag} frames, {rate})"

    def _pick_topic(self, topic: str, images: list[str]) -> str:
        """The image topic to replay: ``topic`` if given, else the bag's only one or its camera/image_raw;
        else the reader is closed and a CameraSourceError says why."""
        if topic:
            if topic not in images:
                self.close()
                raise CameraSourceError(f"bag {self.path} has no {IMAGE} topic {topic} "
                                        f"(its image topics: {', '.join(images) or 'none'})")
            return topic
        if len(images) == 1:
            return images[0]
        raw = [t for t in images if t.endswith((names.CAMERA_IMAGE, names.CAMERA_IMAGE_COMPRESSED))]
        if len(raw) != 1:
            self.close()
            raise CameraSourceError(
                f"bag {self.path}: " + (f"several image topics ({', '.join(images)}); pick one with "
                                        f"bag://{self.path}?topic=NAME" if images else
                                        "no sensor_msgs/msg/Image or CompressedImage topic (record "
                                        "camera/image_raw or camera/image_raw/compressed)"))
        return raw[0]

    def _open_reader(self, topic: str) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
            self._reader.open()
        except Exception as exc:
            first = next((x.strip() for x in str(exc).splitlines() if x.strip()), type(exc).__name__)
            raise CameraSourceError(f"cannot read bag {self.path}: {first}") from None
        conns = self._reader.connections
        raw_topics = sorted({c.topic for c in conns if c.msgtype == IMAGE})
        jpeg_topics = sorted({c.topic for c in conns if c.msgtype == COMPRESSED})
        # raw images where the bag has them (as before); else its compressed ones (./rpa sim --bag)
        if topic:
            images = raw_topics + jpeg_topics
        else:
            images = raw_topics or jpeg_topics
        topic = self._pick_topic(topic, images)
        self.topic = topic
        # camera/image_raw/compressed: its siblings are those of camera/image_raw
        base = topic.removesuffix("/compressed").rsplit("/", 1)[0]
        self._conns = [c for c in conns if c.topic == topic]
        self.frames_in_bag = sum(c.msgcount for c in self._conns)
        if self.frames_in_bag == 0:
            self.close()
            raise CameraSourceError(f"bag {self.path}: no messages on {topic}")
        stamps = []
        side = [c for c in conns if (c.topic, c.msgtype) in ((f"{base}/camera_info", INFO),
                                                              (f"{base}/ground_truth/target_pose", POSE))]
        for conn, _, raw in self._reader.messages(connections=side):
            msg = self._reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == INFO and self._model is None:
                try:
                    self._model = CameraModel.from_msg(msg)
                except Exception as exc:
                    self._error(f"{self.path.name}: recorded camera_info unusable ({exc}); none published")
            elif conn.msgtype == POSE:
                p, o = msg.pose.position, msg.pose.orientation
                self._truth[header_stamp_ns(msg)] = Pose.from_quaternion([o.x, o.y, o.z, o.w], [p.x, p.y, p.z])
        for conn, _, raw in self._reader.messages(connections=self._conns):
            if len(stamps) >= 200:
                break
            msg = self._reader.deserialize(raw, conn.msgtype)
            w, h = getattr(msg, "width", 0), getattr(msg, "height", 0)  # a CompressedImage has none
            if self.native_size is None and w and h:
                self.native_size = (int(w), int(h))  # the recorded size, known before playing
            stamps.append(header_stamp_ns(msg))
        dt = np.diff(np.sort(np.array(stamps, dtype=np.int64))) * 1e-9
        dt = dt[dt > 0]
        self.recorded_fps = float(1.0 / np.median(dt)) if dt.size else 0.0
        self.fps = self.requested_fps or self.recorded_fps
        with self._lock:
            self.stats.header_frames = self.frames_in_bag

    def camera_model(self) -> CameraModel | None:
        return self._model

    @property
    def camera_model_from(self) -> str:
        return f"the camera_info recorded in {self.path.name}"

    @property
    def has_ground_truth(self) -> bool:
        return bool(self._truth)

    def open(self) -> BagSource:
        if self._messages is None:
            self._messages = iter(self._reader.messages(connections=self._conns))
            self._set_connected(True)
        return self

    def close(self) -> None:
        super().close()
        if self._reader is not None:
            reader, self._reader = self._reader, None
            try:
                reader.close()
            except Exception as exc:  # closing must not raise
                self.on_event("debug", f"{self.path.name}: closing the bag: {exc}")

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        """The next recorded image at its time; :class:`EndOfStream` after the last one."""
        if self._messages is None:
            self.open()
        while True:
            if self._stop.is_set() or self._reader is None:
                raise EndOfStream(f"{self.description}: closed")
            try:
                conn, _, raw = next(self._messages)
            except StopIteration:
                n = self.stats.frames_read_in_pass
                self.on_event("info", f"{self.description}: end of the bag after {n} frames")
                raise EndOfStream(f"{self.description}: played all {n} frames") from None
            msg = self._reader.deserialize(raw, conn.msgtype)
            stamp = header_stamp_ns(msg)
            index = self._index
            self._index += 1
            try:
                image = _decode(msg, conn.msgtype)
            except ImageCodecError as exc:
                with self._lock:
                    self.stats.read_failures += 1
                self._error(f"{self.path.name}: frame {index} ({stamp} ns) not decodable ({exc}), skipped")
                continue
            with self._lock:
                self.stats.captured += 1
                self.stats.frames_read_in_pass += 1
            if self._wait(stamp):
                with self._lock:
                    self.stats.late += 1
            truth = self._truth.get(stamp)
            return self._emit(image, stamp, index, "", RecordedTruth(truth) if truth is not None else None)

    def _wait(self, stamp_ns: int) -> bool:
        """Sleep until the frame's slot; True when it is more than a period late."""
        if self._pacer is not None:
            return self._pacer.wait(self._stop)
        now = time.monotonic()
        if self._first is None:
            self._first = (stamp_ns, now)
            return False
        due = self._first[1] + (stamp_ns - self._first[0]) * 1e-9
        if due > now:
            self._stop.wait(due - now)
            return False
        period = 1.0 / self.recorded_fps if self.recorded_fps else 0.0
        return now - due > period


def _decode(msg: Any, msgtype: str) -> np.ndarray:
    """A recorded image as ``OutputFormat.apply`` takes it (mono8, mono16, bgr8 or bgra8)."""
    if msgtype == COMPRESSED:
        import cv2

        image = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ImageCodecError(f"compressed image ({msg.format or 'no format'}) cannot be decoded")
        return image  # grey (2-D) or BGR, as OpenCV decodes a JPEG or PNG
    image = image_to_array(msg)
    return image if msg.encoding in _NATIVE else convert(image, msg.encoding, "bgr8")
