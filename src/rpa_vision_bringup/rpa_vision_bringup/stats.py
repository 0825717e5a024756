"""Stream statistics for monitoring and post-flight analysis (pure Python)."""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field


@dataclass
class StreamStats:
    """Arrivals of one stream: count, rate, latency (receive time - header stamp), gaps.

    ``expected_period_s`` (if known) lets it count frames missing between arrivals:
    a gap between successive header stamps of more than 1.5 periods counts
    ``round(gap / period) - 1`` missing frames.
    """

    expected_period_s: float | None = None
    count: int = 0
    first_rx: float = math.nan
    last_rx: float = math.nan
    first_stamp: float = math.nan
    last_stamp: float = math.nan
    missing: int = 0
    latencies_s: array = field(default_factory=lambda: array("d"))  # 8 bytes a frame: 1.7 MB a day at 30 fps
    out_of_order: int = 0
    warmup_s: float = 1.0
    _steady_first: tuple[int, float] | None = None  # (count, rx) of the first arrival after the warm-up

    def add(self, stamp_s: float, rx_s: float, latency_s: float | None = None) -> None:
        """One arrival; ``latency_s`` overrides ``rx_s - stamp_s`` (e.g. with a sim clock's lag removed)."""
        if self.count == 0:
            self.first_rx = rx_s
            self.first_stamp = stamp_s
        elif self.expected_period_s and stamp_s > self.last_stamp:
            gap = stamp_s - self.last_stamp
            if gap > 1.5 * self.expected_period_s:
                self.missing += max(0, round(gap / self.expected_period_s) - 1)
        if self.count and stamp_s <= self.last_stamp:
            self.out_of_order += 1
        self.count += 1
        if self._steady_first is None and rx_s - self.first_rx >= self.warmup_s:
            self._steady_first = (self.count, rx_s)
        self.last_rx = rx_s
        self.last_stamp = max(stamp_s, self.last_stamp) if self.count > 1 else stamp_s
        self.latencies_s.append(rx_s - stamp_s if latency_s is None else latency_s)

    @property
    def rate_hz(self) -> float:
        """Mean arrival rate between the first and the last arrival."""
        if self.count < 2 or not self.last_rx > self.first_rx:
            return 0.0
        return (self.count - 1) / (self.last_rx - self.first_rx)

    @property
    def steady_rate_hz(self) -> float:
        """Arrival rate after the first ``warmup_s`` (start-up stalls of a pipeline excluded)."""
        if self._steady_first is None:
            return 0.0
        n0, t0 = self._steady_first
        if self.count - n0 < 1 or not self.last_rx > t0:
            return 0.0
        return (self.count - n0) / (self.last_rx - t0)

    @property
    def stream_rate_hz(self) -> float:
        """Frames per second of *stream* time (header stamps): on simulated time, the rate the
        flight had in its own clock; on wall time, it also counts frames the source dropped."""
        span = self.last_stamp - self.first_stamp
        if self.count < 2 or not span > 0:
            return 0.0
        return (self.count - 1) / span

    @property
    def realtime_factor(self) -> float:
        """Stream time elapsed per wall second between the first and the last arrival (1 = real time)."""
        rx = self.last_rx - self.first_rx
        if self.count < 2 or not rx > 0:
            return math.nan
        return (self.last_stamp - self.first_stamp) / rx

    def latency_percentile_ms(self, q: float) -> float:
        if not self.latencies_s:
            return math.nan
        xs = sorted(self.latencies_s)
        k = (len(xs) - 1) * q / 100.0
        lo, hi = math.floor(k), math.ceil(k)
        return 1000.0 * (xs[lo] + (xs[hi] - xs[lo]) * (k - lo))

    def summary(self) -> dict[str, float | int]:
        return {
            "frames": self.count,
            "rate_hz": round(self.rate_hz, 3),
            "steady_rate_hz": round(self.steady_rate_hz, 3),
            "stream_rate_hz": round(self.stream_rate_hz, 3),
            "realtime_factor": round(self.realtime_factor, 3),
            "missing": self.missing,
            "out_of_order": self.out_of_order,
            "latency_median_ms": round(self.latency_percentile_ms(50), 3),
            "latency_p95_ms": round(self.latency_percentile_ms(95), 3),
            "latency_max_ms": round(self.latency_percentile_ms(100), 3),
        }
