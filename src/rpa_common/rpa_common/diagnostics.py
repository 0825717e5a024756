"""A small diagnostic publisher (diagnostic_updater is not available from PyPI).

Each node owns one :class:`Diagnostics`. The hot path only bumps counters and
stores values (no I/O, no allocation beyond a dict update); a timer publishes a
``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` once per period, with
per-second rates derived from the counters.
"""

from __future__ import annotations

import time
from collections import defaultdict

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from rpa_common.qos import RELIABLE_QOS

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                          DiagnosticStatus.ERROR, DiagnosticStatus.STALE)


class Diagnostics:
    """Counters, values and a status level, published periodically on /diagnostics."""

    def __init__(self, node: Node, name: str, period_s: float = 1.0, hardware_id: str = "") -> None:
        self._node = node
        self.name = f"{node.get_name()}: {name}"
        self.hardware_id = hardware_id
        self.counters: dict[str, int] = defaultdict(int)
        self.values: dict[str, str] = {}
        self.level = OK
        self.message = "starting"
        self.last_error = ""
        self._rate_base: dict[str, int] = {}
        self._rate_t = time.monotonic()
        self.rates: dict[str, float] = {}
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        self._timer = node.create_timer(period_s, self.publish)

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] += n

    def set(self, key: str, value: object) -> None:
        self.values[key] = value if isinstance(value, str) else _fmt(value)

    def status(self, level: int, message: str) -> None:
        self.level = level
        self.message = message

    def error(self, key: str, message: str) -> None:
        """Count a problem under ``key`` and remember it as the last error."""
        self.counters[key] += 1
        self.last_error = message

    def snapshot(self) -> DiagnosticStatus:
        now = time.monotonic()
        dt = max(now - self._rate_t, 1e-9)
        self.rates = {k: (v - self._rate_base.get(k, 0)) / dt for k, v in self.counters.items()}
        self._rate_base = dict(self.counters)
        self._rate_t = now
        kv = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        kv += [KeyValue(key=f"{k} rate (1/s)", value=f"{r:.2f}") for k, r in sorted(self.rates.items())]
        kv += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        if self.last_error:
            kv.append(KeyValue(key="last error", value=self.last_error))
        return DiagnosticStatus(level=self.level, name=self.name, message=self.message,
                                hardware_id=self.hardware_id, values=kv)

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.snapshot()]
        self._pub.publish(msg)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
