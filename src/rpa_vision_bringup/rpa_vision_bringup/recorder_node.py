"""``recorder``: records topics to a rosbag2 bag (MCAP by default), like ``ros2 bag record``.

ros2bag is not on PyPI. This node subscribes raw (the CDR bytes are written as
received, never deserialised). The bag timestamp is the receive time, as rosbag2 does;
the header stamps inside the messages keep the capture times for analysis.

Which topics, and from when:

- ``topics`` names what to record (or ``all_topics:=true``: everything that appears).
- ``topic_types`` gives the types of topics known up front, one ``topic:pkg/msg/Type`` per
  entry (the suite's own topics are listed by default). A recorded topic with a known type
  is subscribed at start, before any publisher exists, so it is recorded from its first
  message. Those subscriptions are best effort (volatile), which matches both reliable and
  best-effort publishers.
- Any other recorded topic is subscribed when discovered (every ``discovery_period_s``),
  matching its publishers' reliability (best effort if any publisher is best effort, as
  images are); what it published before that is not in the bag.

``recording <topic> [<type>]`` is logged once the topic's subscription has a publisher, and the
topic joins the ``recording`` value of ``/diagnostics`` (comma-separated): that value, not the
log line, is the interface for whoever waits until a topic is recorded.

``offered_qos_profiles`` (the MCAP channel and ``metadata.yaml``) holds the QoS its publishers
offered, as rosbag2 records it: looked up when the topic's publisher is discovered, or at its
first message if that comes sooner.

Crash safety (see :mod:`rpa_vision_bringup.recording`): every ``flush_period_s`` the data is
flushed to the file and ``metadata.yaml`` rewritten, so ``kill -9`` loses at most that
period; ``recorder --reindex BAG`` repairs such a bag for every reader. A write error (a
full disk) is logged and turns ``/diagnostics`` ERROR at once; the recorder then keeps what
it wrote and exits 1 with one line. ``/diagnostics`` turns WARN when nothing was recorded
for ``no_data_warn_s``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import time
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rpa_common.cli import cli_main
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.log import SafeLog
from rpa_common.node_main import NodeFailed, run_node
from rpa_common.params import Param, ParamSpec

from rpa_common import names
from rpa_vision_bringup.recording import BagWriter, normalize_type, offered_qos, reindex

DEFAULT_TOPICS = [
    names.CAMERA_INFO, names.CAMERA_GROUND_TRUTH,
    names.VPS_TARGET_POSE, names.VPS_TARGET_POSE_COV, names.VPS_VEHICLE_POSE, names.VPS_VEHICLE_POSE_COV,
    names.VPS_STATUS, names.DIAGNOSTICS,
]

# The types of the suite's topics: a recorded topic listed here is subscribed at start.
DEFAULT_TOPIC_TYPES = [f"{topic}:{msgtype}" for topic, msgtype in (
    (names.CAMERA_IMAGE, "sensor_msgs/msg/Image"),
    (names.CAMERA_IMAGE_COMPRESSED, "sensor_msgs/msg/CompressedImage"),
    (names.CAMERA_INFO, "sensor_msgs/msg/CameraInfo"),
    (names.CAMERA_GROUND_TRUTH, "geometry_msgs/msg/PoseStamped"),
    (names.VPS_TARGET_POSE, "geometry_msgs/msg/PoseStamped"),
    (names.VPS_TARGET_POSE_COV, "geometry_msgs/msg/PoseWithCovarianceStamped"),
    (names.VPS_VEHICLE_POSE, "geometry_msgs/msg/PoseStamped"),
    (names.VPS_VEHICLE_POSE_COV, "geometry_msgs/msg/PoseWithCovarianceStamped"),
    (names.VPS_STATUS, "rpa_interfaces/msg/VpsStatus"),
    (names.AUTOPILOT_STATE, "rpa_interfaces/msg/AutopilotState"),
    (names.AUTOPILOT_EKF_STATUS, "rpa_interfaces/msg/AutopilotEkfStatus"),
    (names.AUTOPILOT_LOCAL_POSITION, "rpa_interfaces/msg/AutopilotLocalPosition"),
    (names.AUTOPILOT_STATUSTEXT, "rpa_interfaces/msg/AutopilotStatusText"),
    (names.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
)]

# Matches reliable and best-effort publishers alike (and volatile and transient-local ones).
EARLY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

REINDEX_HELP = """Repair a bag that was not closed (kill -9, a crash, a full disk), like `ros2 bag reindex`:
  recorder --reindex BAG [BAG ...]"""

PARAMETERS = ParamSpec(
    Param("topics", DEFAULT_TOPICS, "Topics to record (relative names resolve in the node's namespace)"),
    Param("all_topics", False, "Record every topic that appears"),
    Param("topic_types", DEFAULT_TOPIC_TYPES, "Types of topics known up front, as 'topic:pkg/msg/Type'; a recorded "
          "topic listed here is subscribed at start (best effort: matches any publisher) and recorded from its "
          "first message"),
    Param("output", "bags/rpa_%Y%m%d_%H%M%S", "Bag folder to create; strftime fields (%Y, %H ...) are filled "
          "with the start time"),
    Param("storage", "mcap", "Bag storage plugin", choices=("mcap", "sqlite3")),
    Param("discovery_period_s", 0.5, "How often to look for new topics", 0.05, 10.0),
    Param("flush_period_s", 1.0, "Flush to disk and rewrite metadata.yaml this often: what a kill -9 can lose",
          0.05, 60.0),
    Param("fsync", True, "fsync at each flush (survives a power cut, not only a crash)"),
    Param("no_data_warn_s", 10.0, "Diagnostics WARN when nothing was recorded this long", 0.1, 3600.0),
    notes=REINDEX_HELP,
)


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` -> the Python message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def parse_topic_types(entries: Sequence[str]) -> dict[str, str]:
    """``["topic:pkg/msg/Type", ...]`` -> {topic: type}; a malformed entry is a UserError."""
    out: dict[str, str] = {}
    for e in entries:
        if not e.strip():
            continue
        topic, sep, msgtype = e.strip().rpartition(":")
        if not sep or not topic or msgtype.count("/") not in (1, 2):
            raise UserError(f"parameter 'topic_types': '{e}' is not 'topic:pkg/msg/Type'")
        out[topic.strip()] = normalize_type(msgtype)
    return out


def recording_topics(diagnostics: Mapping[str, str]) -> set[str]:
    """The topics a recorder's /diagnostics values say it records (the ``recording`` value read back)."""
    return set(diagnostics.get("recording", "").split(", ")) - {""}


class Recorder(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        self.log = SafeLog(self.get_logger)
        p = PARAMETERS.declare(self)
        topics, self.all_topics, types, out = p["topics"], p["all_topics"], p["topic_types"], p["output"]
        storage, period, flush, fsync = p["storage"], p["discovery_period_s"], p["flush_period_s"], p["fsync"]
        no_data = p["no_data_warn_s"]
        self.wanted = {self.resolve_topic_name(t) for t in topics}
        self.known_types = {self.resolve_topic_name(t): ty for t, ty in parse_topic_types(types).items()}
        path = Path(datetime.now().strftime(out)).expanduser()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.failed = ""
        self.diag = Diagnostics(self, "recorder")
        self.bag = BagWriter(path, storage=storage, flush_period_s=flush, fsync=fsync, on_error=self._on_writer_error)
        self.diag.set("output", str(path))
        self.diag.status(OK, "recording")
        self.diag.expect_flow("messages", no_data, "recorded messages", level=WARN)
        self._subs: dict[str, object] = {}
        self._early: dict[str, str] = {}  # topic -> type, subscribed at start, not yet announced
        self._recording: set[str] = set()  # announced: in the log line and the "recording" diagnostics value
        self._qos_sent: set[str] = set()  # topics whose publishers' offered QoS went to the bag
        self.diag.set("recording", "")
        for topic, msgtype in sorted(self.known_types.items()):
            if self.all_topics or topic in self.wanted:
                self._subscribe(topic, msgtype, EARLY_QOS, announce=False)
        steady_timer(self, period, self._discover)
        steady_timer(self, 0.1, self._check_writer)
        self.log.info(f"recording to {path} ({storage})", throttle=False)
        if self._early:
            self.log.info(f"subscribed at start to {len(self._early)} topics of known type: "
                          + ", ".join(sorted(self._early)), throttle=False)
        self._discover()

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile, announce: bool) -> None:
        try:
            cls = message_class(msgtype)
            self.bag.add_topic(topic, msgtype)
        except (ImportError, AttributeError, ValueError, UserError) as exc:
            self.diag.error("unrecordable topics", f"{topic}: {exc}")
            self.log.warning(f"{topic} [{msgtype}] cannot be recorded: {exc}", key=f"unrecordable {topic}")
            self._subs[topic] = None
            return
        self._subs[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self._on_msg(t, data), qos, raw=True)
        if announce:
            self._announce(topic, msgtype)
        else:
            self._early[topic] = msgtype

    def _announce(self, topic: str, msgtype: str) -> None:
        """Say a topic is being recorded: once in the log, and in /diagnostics (``recording``: the
        topics, comma-separated), which is what tools and tests wait on."""
        self._send_qos(topic)
        self.log.info(f"recording {topic} [{msgtype}]", throttle=False)
        self._recording.add(topic)
        self.diag.set("recording", ", ".join(sorted(self._recording)))

    def _discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic, msgtype in list(self._early.items()):
            sub = self._subs.get(topic)
            types = graph.get(topic, [])
            if types and msgtype not in types:
                self.diag.error("type mismatches", f"{topic} is published as {types}, recorded as {msgtype}")
                self.log.warning(f"{topic} is published as {', '.join(types)} but topic_types says {msgtype}: "
                                 "nothing of it is recorded", key=f"mismatch {topic}", period_s=30.0)
            if sub is not None and sub.get_publisher_count() > 0:
                self._announce(topic, msgtype)
                del self._early[topic]
        for topic, types in graph.items():
            if topic in self._subs or not (self.all_topics or topic in self.wanted):
                continue
            if len(types) != 1:
                self.log.warning(f"{topic} has several types {types}; not recorded", key=f"types {topic}",
                                 period_s=10.0)
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            best_effort = any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs)
            qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE)
            self._subscribe(topic, types[0], qos, announce=True)

    def _send_qos(self, topic: str) -> None:
        """Once per topic: its publishers' offered QoS to the bag (offered_qos_profiles)."""
        if topic not in self._qos_sent:
            self._qos_sent.add(topic)
            self.bag.set_offered_qos(topic, [offered_qos(p.qos_profile)
                                             for p in self.get_publishers_info_by_topic(topic)])

    def _on_msg(self, topic: str, data: bytes) -> None:
        self._send_qos(topic)
        if not self.bag.write(topic, time.time_ns(), data):
            self.diag.count("dropped")
        else:
            self.diag.count("messages")

    def _on_writer_error(self, message: str) -> None:
        """From the writer thread: log at once, diagnostics ERROR at once."""
        self.log.error(message, key="writer")
        self.diag.error("write errors", message)
        if self.bag.error is not None:
            self.diag.status(ERROR, f"bag write failed: {self.bag.error}")
            self.diag.publish()

    def _check_writer(self) -> None:
        self.diag.set("messages on disk", self.bag.flushed_messages)
        if self.bag.error is not None and not self.failed:
            self.failed = f"writing the bag failed: {self.bag.error}"
            raise NodeFailed(self.failed)

    def close(self) -> None:
        self.bag.close()
        res = self.bag.result
        if res is not None:  # salvaged after a write error: every count is what the bag holds, read back
            received = sum(s.messages for s in self.bag.stats.values())
            print(f"recorder: kept {res.messages} messages on {len(res.topics)} topics in {self.bag.path} "
                  f"({_on_disk_mb(self.bag.path):.1f} MB on disk; {received} received, "
                  f"{max(0, received - res.messages)} not kept)" + (f"; {res.note}" if res.note else ""), flush=True)
            for topic, n in sorted(res.topics.items()):
                s = self.bag.stats.get(topic)
                print(f"  {topic}: {n} msgs kept" + (f" of {s.messages} received" if s is not None else ""),
                      flush=True)
        else:
            counts = {t: s.messages for t, s in self.bag.stats.items()}
            print(f"recorder: wrote {sum(counts.values())} messages on {len(counts)} topics to {self.bag.path}",
                  flush=True)
            for topic, n in sorted(counts.items()):
                s = self.bag.stats[topic]
                print(f"  {topic}: {n} msgs, {s.bytes / 1e6:.1f} MB, {s.dropped} dropped", flush=True)
        if self.bag.error is not None and not self.failed:
            self.failed = f"writing the bag failed: {self.bag.error}"
            print(f"recorder: failed: {self.failed}", file=sys.stderr, flush=True)


def _on_disk_mb(bag: Path) -> float:
    """What the bag's files take on disk (blocks allocated, so a full disk never shows more than it holds)."""
    total = 0
    for f in Path(bag).iterdir():
        with contextlib.suppress(OSError):
            total += f.stat().st_blocks * 512
    return total / 1e6


def _reindex(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="recorder --reindex", description=REINDEX_HELP.split("\n", maxsplit=1)[0])
    p.add_argument("--reindex", nargs="+", type=Path, required=True, metavar="BAG")
    for bag in p.parse_args(argv).reindex:
        print(f"recorder: {reindex(bag).line()}", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    if "--reindex" in args[1:]:
        return cli_main(_reindex, args[1:], prog="recorder")
    nodes: list[Recorder] = []

    def factory() -> Recorder:
        nodes.append(Recorder())
        return nodes[-1]

    rc = run_node(factory, "Record topics to a rosbag2 bag (MCAP or sqlite3).", args,
                  parameters_help=PARAMETERS.help())
    if rc == 0 and nodes and nodes[0].failed:
        rc = 1
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
