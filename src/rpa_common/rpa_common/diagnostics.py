"""A small diagnostic publisher (diagnostic_updater is not available from PyPI).

Each node owns one :class:`Diagnostics`. The hot path only bumps counters and
stores values (no I/O, no allocation beyond a dict update); a timer publishes a
``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` once per period, with
per-second rates derived from the counters.

Health follows the data, not the connection: :meth:`Diagnostics.expect_flow` names a
counter that must keep moving (frames, poses, heartbeats). When it has not moved for
``within_s`` the status turns WARN or ERROR ("no poses for 3.2 s"), whatever the node's
own status says, and back when it moves again. A failure while publishing is counted
and never escapes the timer (it would stop the executor).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from rpa_common import names
from rpa_common.clock import steady_timer
from rpa_common.qos import RELIABLE_QOS

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                          DiagnosticStatus.ERROR, DiagnosticStatus.STALE)


@dataclass
class _Flow:
    key: str
    within_s: float
    what: str
    level: int
    last_value: int = -1
    last_change: float = 0.0
    error_after_s: float | None = None


class Diagnostics:
    """Counters, values and a status level, published periodically on /diagnostics."""

    def __init__(self, node: Node, name: str, period_s: float = 1.0, hardware_id: str = "") -> None:
        self._node = node
        # "<node>: <name>" as diagnostic_updater has it; in a namespace "uav1/<node>: <name>", so that
        # a fleet's vehicles stay apart on the one, absolute /diagnostics topic.
        ns = node.get_namespace().strip("/")
        self.name = f"{ns + '/' if ns else ''}{node.get_name()}: {name}"
        self.hardware_id = hardware_id
        self.counters: dict[str, int] = defaultdict(int)
        self.values: dict[str, str] = {}
        self.level = OK
        self.message = "starting"
        self.last_error = ""
        self._rate_base: dict[str, int] = {}
        self._rate_t = time.monotonic()
        self.clock = time.monotonic  # the flows' clock (steady; a test may replace it)
        self.rates: dict[str, float] = {}
        self._flows: dict[str, _Flow] = {}
        self._lock = threading.Lock()
        self.publish_failures = 0
        self._pub = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, RELIABLE_QOS)
        # On the steady clock: under use_sim_time a node timer stops whenever /clock pauses,
        # and that is exactly when health must still be published.
        self._timer = steady_timer(node, period_s, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] += n
            flow = self._flows.get(key)
            if flow is not None and n:  # a flow's age runs from its last count, not from the next publish
                flow.last_value, flow.last_change = self.counters[key], self.clock()

    def expect_flow(self, key: str, within_s: float, what: str = "", level: int = ERROR,
                    error_after_s: float | None = None) -> None:
        """The counter ``key`` must grow at least once every ``within_s`` seconds, else ``level``; with
        ``error_after_s``, a flow that has moved before and then stops for that long is ERROR (data
        that stopped, as against data that has not started yet)."""
        with self._lock:
            self.counters[key] += 0
            self._flows[key] = _Flow(key, float(within_s), what or key, level,
                                     self.counters[key], self.clock(), error_after_s)

    def stop_expecting(self, key: str) -> None:
        with self._lock:
            self._flows.pop(key, None)

    def flow_problem(self, now: float | None = None) -> tuple[int, str]:
        """The worst stalled flow as (level, message), or (OK, "") when all move."""
        now = self.clock() if now is None else now
        worst = (OK, "")
        with self._lock:
            for f in self._flows.values():
                v = self.counters.get(f.key, 0)
                if v != f.last_value:
                    f.last_value, f.last_change = v, now
                    continue
                age = now - f.last_change
                level = f.level
                if f.error_after_s is not None and v > 0 and age >= f.error_after_s:
                    level = ERROR
                if age >= f.within_s and level > worst[0]:
                    worst = (level, f"no {f.what} for {age:.1f} s")
        return worst

    def set(self, key: str, value: object) -> None:
        text = value if isinstance(value, str) else _fmt(value)
        with self._lock:
            self.values[key] = text

    def status(self, level: int, message: str) -> None:
        self.level = level
        self.message = message

    def error(self, key: str, message: str) -> None:
        """Count a problem under ``key`` and remember it as the last error."""
        with self._lock:
            self.counters[key] += 1
        self.last_error = message

    def snapshot(self) -> DiagnosticStatus:
        now = time.monotonic()
        dt = max(now - self._rate_t, 1e-9)
        with self._lock:
            counters = dict(self.counters)
        self.rates = {k: (v - self._rate_base.get(k, 0)) / dt for k, v in counters.items()}
        self._rate_base = counters
        self._rate_t = now
        level, message = self.level, self.message
        flow_level, flow_message = self.flow_problem()
        if flow_level > level:
            level, message = flow_level, flow_message
        elif flow_message:
            message = f"{message}; {flow_message}"
        kv = [KeyValue(key=k, value=str(v)) for k, v in sorted(counters.items())]
        kv += [KeyValue(key=f"{k} rate (1/s)", value=f"{r:.2f}") for k, r in sorted(self.rates.items())]
        with self._lock:
            values = sorted(self.values.items())
        kv += [KeyValue(key=k, value=v) for k, v in values]
        if self.last_error:
            kv.append(KeyValue(key="last error", value=self.last_error))
        return DiagnosticStatus(level=level, name=self.name, message=message,
                                hardware_id=self.hardware_id, values=kv)

    def publish(self) -> None:
        try:
            msg = DiagnosticArray()
            msg.header.stamp = self._node.get_clock().now().to_msg()
            msg.status = [self.snapshot()]
            self._pub.publish(msg)
        except Exception:  # e.g. during shutdown; never stop the executor
            self.publish_failures += 1


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
