"""``flight_monitor``: watches the suite's topics and reports rate, latency and gaps.

It subscribes to the camera image (sensor-data QoS, like any consumer) and prints
one line per ``report_period_s``; on shutdown (SIGINT, or ``duration_s`` after the
first frame) it prints a summary and, if ``summary_path`` is set, writes it as
JSON (the simulated flight reads it).

``duration_s`` is measured in stream time (the images' header stamps), so on simulated
time a flight lasts that many *simulated* seconds however slowly the simulation runs. Latency is receive wall
time minus the header stamp: on simulated time it includes the simulation's lag behind
wall time: the monitor then also listens to ``/clock`` and removes that lag (the wall time a
clock tick arrived minus its value), so the latency it reports is the transport's.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from rclpy.node import Node
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import Diagnostics
from rpa_common.node_main import NodeFinished, run_node
from rpa_common.params import Param, ParamSpec
from rpa_common.qos import SENSOR_QOS
from rpa_common.stamps import header_stamp_s, stamp_s
from sensor_msgs.msg import Image

from rpa_common import names
from rpa_vision_bringup.stats import StreamStats

PARAMETERS = ParamSpec(
    Param("image_topic", names.CAMERA_IMAGE, "Image topic to watch"),
    Param("expected_fps", 30.0, "Camera rate, for counting missing frames", 0.1, 1000.0),
    Param("report_period_s", 1.0, "Seconds between report lines", 0.1, 60.0),
    Param("summary_path", "", "Write the final summary here as JSON ('' = don't)"),
    Param("duration_s", 0.0, "Stop this long after the first frame, in stream time (0 = run until stopped)", min=0.0),
)


class FlightMonitor(Node):
    def __init__(self) -> None:
        super().__init__("flight_monitor")
        p = PARAMETERS.declare(self)
        self.image_topic, fps, period = p["image_topic"], p["expected_fps"], p["report_period_s"]
        self.summary_path, self.duration_s = p["summary_path"], p["duration_s"]
        self.image = StreamStats(expected_period_s=1.0 / fps)
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self._sim_lag_s: float | None = None
        if self.sim_time:
            from rosgraph_msgs.msg import Clock

            self.create_subscription(Clock, names.CLOCK, self._on_clock, 10)
        self._last_report = (0, time.monotonic())
        self.diag = Diagnostics(self, "flight monitor")
        self.create_subscription(Image, self.image_topic, self._on_image, SENSOR_QOS)
        steady_timer(self, period, self._report)

    def _on_clock(self, msg) -> None:
        self._sim_lag_s = time.time() - stamp_s(msg.clock)

    def _on_image(self, msg: Image) -> None:
        rx, st = time.time(), header_stamp_s(msg)
        self.image.add(st, rx, None if self._sim_lag_s is None else rx - st - self._sim_lag_s)

    def _report(self) -> None:
        if self.duration_s and self.image.count and self.image.last_stamp - self.image.first_stamp >= self.duration_s:
            raise NodeFinished
        n0, t0 = self._last_report
        now = time.monotonic()
        n = self.image.count
        rate = (n - n0) / (now - t0)
        self._last_report = (n, now)
        lat = self.image.latencies_s[n0:n]
        med = sorted(lat)[len(lat) // 2] * 1000 if lat else float("nan")
        self.get_logger().info(f"{self.image_topic}: {n} frames, {rate:5.1f} fps, latency median {med:5.1f} ms, "
                               f"missing {self.image.missing}")
        self.diag.set("image rate (Hz)", rate)
        self.diag.set("frames", n)
        self.diag.set("missing", self.image.missing)

    def close(self) -> None:
        summary = {"image_topic": self.image_topic, "clock": "sim_time" if self.sim_time else "wall",
                   **self.image.summary()}
        print("SUMMARY " + json.dumps(summary), flush=True)
        if self.summary_path:
            Path(self.summary_path).write_text(json.dumps(summary, indent=2))


def main(argv=None) -> int:
    return run_node(FlightMonitor, "Watch the camera stream: rate, latency, missing frames.", argv,
                    parameters_help=PARAMETERS.help())


if __name__ == "__main__":
    raise SystemExit(main())
