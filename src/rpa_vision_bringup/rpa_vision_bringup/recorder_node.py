"""``recorder``: records topics to a rosbag2 bag (MCAP by default), like ``ros2 bag record``.

ros2bag is not on PyPI. This node subscribes raw (the CDR bytes are written as
received, never deserialised), discovers the requested topics as they appear, and
matches each topic's publishers' reliability (best effort if any publisher is best
effort, as images are). The bag timestamp is the receive time, as rosbag2 does;
the header stamps inside the messages keep the capture times for analysis.
"""

from __future__ import annotations

import importlib
import time
from datetime import datetime
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rpa_common.diagnostics import Diagnostics
from rpa_common.errors import UserError
from rpa_common.node_main import run_node
from rpa_common.params import declare

from rpa_vision_bringup.recording import BagWriter

DEFAULT_TOPICS = [
    "camera/camera_info", "camera/ground_truth/target_pose",
    "vps/target/pose", "vps/target/pose_cov", "vps/vehicle/pose", "vps/vehicle/pose_cov", "vps/status",
    "/diagnostics",
]


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` -> the Python message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Recorder(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        topics = declare(self, "topics", DEFAULT_TOPICS,
                         "Topics to record (relative names resolve in the node's namespace)")
        self.all_topics = declare(self, "all_topics", False, "Record every topic that appears")
        out = declare(self, "output", "bags/rpa_%Y%m%d_%H%M%S",
                      "Bag folder to create; strftime fields (%Y, %H ...) are filled with the start time")
        storage = declare(self, "storage", "mcap", "Bag storage plugin", choices=("mcap", "sqlite3"))
        period = declare(self, "discovery_period_s", 0.5, "How often to look for new topics", 0.05, 10.0)
        self.wanted = {self.resolve_topic_name(t) for t in topics}
        path = Path(datetime.now().strftime(out)).expanduser()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.bag = BagWriter(path, storage=storage)
        self.diag = Diagnostics(self, "recorder")
        self.diag.set("output", str(path))
        self._subs: dict[str, object] = {}
        self.create_timer(period, self._discover)
        self._discover()
        self.get_logger().info(f"recording to {path} ({storage})")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not (self.all_topics or topic in self.wanted):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"{topic} has several types {types}; not recorded",
                                          throttle_duration_sec=10.0)
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            best_effort = any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs)
            qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE)
            try:
                cls = message_class(types[0])
                self.bag.add_topic(topic, types[0])
            except (ImportError, AttributeError, ValueError, UserError) as exc:
                self.diag.error("unrecordable topics", f"{topic}: {exc}")
                self._subs[topic] = None
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on_msg(t, data), qos, raw=True)
            self.get_logger().info(f"recording {topic} [{types[0]}]")

    def _on_msg(self, topic: str, data: bytes) -> None:
        if not self.bag.write(topic, time.time_ns(), data):
            self.diag.count("dropped")
        else:
            self.diag.count("messages")

    def close(self) -> None:
        self.bag.close()
        total = sum(s.messages for s in self.bag.stats.values())
        print(f"recorder: wrote {total} messages on {len(self.bag.stats)} topics to {self.bag.path}", flush=True)
        for topic, s in sorted(self.bag.stats.items()):
            print(f"  {topic}: {s.messages} msgs, {s.bytes / 1e6:.1f} MB, {s.dropped} dropped", flush=True)


def main(argv=None) -> int:
    return run_node(Recorder, "Record topics to a rosbag2 bag (MCAP or sqlite3).", argv)


if __name__ == "__main__":
    raise SystemExit(main())
