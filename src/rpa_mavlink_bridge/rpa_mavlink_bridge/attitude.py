"""The autopilot's attitude on ROS time, free of ROS and of I/O.

ATTITUDE_QUATERNION carries the FRD body's orientation in NED (``q1..q4`` = w, x, y, z) and
the FRD body rates, stamped ``time_boot_ms``, the autopilot's milliseconds since boot.
:func:`imu_from_attitude` turns them into what ``sensor_msgs/Imu`` wants: the FLU body in ENU
(``x, y, z, w``) and FLU rates, through :mod:`rpa_common.rotations` (the suite's one home for
the change of axes). The stamp comes from :class:`TimeSync`.

TIMESYNC (MAVLink common): the bridge sends ``tc1 = 0, ts1 = t_send`` (its ROS time, ns); the
autopilot answers ``tc1 = its boot time (ns), ts1 = t_send`` (echoed), and the answer arrives at
``t_recv``. Assuming the two legs take equally long, the autopilot's clock read ``tc1`` at
``(t_send + t_recv) / 2``, so ``offset = tc1 - (t_send + t_recv) / 2`` maps boot time onto ROS
time (``ros = boot - offset``), with an error of at most half the asymmetry of the round trip.
:class:`TimeSync` keeps the last ``window`` answers and uses the one with the shortest round trip
(a delayed answer is the usual outlier and it can only make the round trip longer; on a clock
that advances in steps, simulated time under ``/clock``, a round trip can even read slightly
negative, down to ``-step_ns``, and such answers are ranked by the size of their round trip), and starts
again when a fresh answer disagrees with the estimate by more than its own round trip plus
``jump_ns`` (the autopilot rebooted, or its clock jumped). A sample whose mapped stamp is more
than ``max_age_ns`` before its arrival, or after it, means the estimate no longer fits (a reboot
since the last answer): it is stamped on arrival instead (source ``stale``) and counted, and the
node asks for the time at once. ``time_boot_ms`` is a uint32 and wraps after 49.7 days: it is
unwrapped against the estimate. Until a first answer has arrived (an
autopilot that does not answer TIMESYNC, or ``timesync`` off), the stamp is the arrival time
minus ``link_delay_s``, a configured estimate of the link's one-way delay (serial at 921600 baud:
a 40-byte message takes 0.4 ms on the wire; the autopilot's scheduler adds up to one loop,
2.5 ms at 400 Hz), and :attr:`TimeSync.source` says ``arrival``.

Uncertainty: ``sensor_msgs/Imu`` wants covariances of the orientation (rotation about the fixed
x, y, z axes) and of the rates; the message has none, so they come from parameters (1-sigma,
degrees and degrees per second, the same on every axis). The linear acceleration is not in the
message: ``linear_acceleration_covariance[0] = -1``, as the Imu message definition says for a
field that is not provided.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from rpa_common.rotations import (
    frd_to_flu,
    matrix_from_quaternion,
    orientation_ned_to_enu,
    quat_xyzw_from_wxyz,
    quaternion_from_matrix,
)


@dataclass(frozen=True)
class ImuSample:
    """One attitude, ROS conventions: FLU body in ENU, FLU rates (rad/s), stamp on ROS time (ns)."""

    stamp_ns: int
    orientation_xyzw: tuple[float, float, float, float]
    angular_velocity_flu: tuple[float, float, float]
    stamp_source: str  # "timesync" or "arrival"


def imu_from_attitude(q_wxyz_ned_frd: tuple[float, float, float, float],
                      rates_frd: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(q_xyzw FLU-in-ENU, rates FLU)`` of ATTITUDE_QUATERNION's ``q`` (w, x, y, z; FRD in NED) and
    ``rollspeed, pitchspeed, yawspeed`` (FRD). ValueError for a zero or non-finite quaternion."""
    q = np.asarray(q_wxyz_ned_frd, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-9 or not np.all(np.isfinite(rates_frd)):
        raise ValueError(f"not an attitude: q {tuple(q_wxyz_ned_frd)}, rates {tuple(rates_frd)}")
    R_ned_frd = matrix_from_quaternion(quat_xyzw_from_wxyz(q / n))
    return quaternion_from_matrix(orientation_ned_to_enu(R_ned_frd)), frd_to_flu(rates_frd)


def imu_covariances(attitude_stddev_deg: float, gyro_stddev_dps: float) -> tuple[list[float], list[float], list[float]]:
    """The three 3x3 row-major covariances of sensor_msgs/Imu: orientation, angular velocity, and the
    linear acceleration's "not provided" (-1 in the first element)."""
    a = math.radians(attitude_stddev_deg) ** 2
    g = math.radians(gyro_stddev_dps) ** 2
    return ([a, 0.0, 0.0, 0.0, a, 0.0, 0.0, 0.0, a], [g, 0.0, 0.0, 0.0, g, 0.0, 0.0, 0.0, g],
            [-1.0] + [0.0] * 8)


@dataclass(frozen=True)
class SyncSample:
    offset_ns: float  # autopilot boot time minus ROS time
    rtt_ns: int
    t_recv_ns: int


class TimeSync:
    """MAVLink TIMESYNC: the autopilot's boot time -> ROS time (see the module docstring)."""

    def __init__(self, window: int = 16, jump_ns: int = 100_000_000, link_delay_s: float = 0.003,
                 max_rtt_ns: int = 1_000_000_000, step_ns: int = 100_000_000,
                 max_age_ns: int = 1_000_000_000) -> None:
        self.window = window
        self.max_age_ns = max_age_ns
        self.implausible = 0  # samples the estimate mapped implausibly (stamped on arrival instead)
        self.step_ns = step_ns
        self.jump_ns = jump_ns
        self.link_delay_ns = round(link_delay_s * 1e9)
        self.max_rtt_ns = max_rtt_ns
        self._samples: deque[SyncSample] = deque(maxlen=window)
        self.best: SyncSample | None = None
        self.resets = 0
        self.rejected = 0  # answers with an impossible or too long round trip

    @property
    def synced(self) -> bool:
        return self.best is not None

    @property
    def source(self) -> str:
        return "timesync" if self.synced else "arrival"

    def on_answer(self, ts1_ns: int, tc1_ns: int, t_recv_ns: int) -> bool:
        """An answer to our request (``ts1`` echoed, ``tc1`` the autopilot's time); False if refused."""
        rtt = t_recv_ns - ts1_ns
        if rtt < -self.step_ns or rtt > self.max_rtt_ns or tc1_ns <= 0:
            self.rejected += 1
            return False
        s = SyncSample(tc1_ns - (ts1_ns + t_recv_ns) / 2.0, abs(rtt), t_recv_ns)
        best = self.best
        if best is not None and abs(s.offset_ns - best.offset_ns) > self.jump_ns + s.rtt_ns + best.rtt_ns:
            self._samples.clear()  # a reboot or a clock jump: the old answers describe another clock
            self.resets += 1
        self._samples.append(s)
        self.best = min(self._samples, key=lambda x: x.rtt_ns)
        return True

    def stamp_ns(self, time_boot_ms: int, t_recv_ns: int) -> tuple[int, str]:
        """ROS time of an autopilot sample, and how it was found ("timesync", "arrival" before any answer,
        or "stale": the estimate put it implausibly far from its arrival, so it is stamped on arrival)."""
        arrival = t_recv_ns - self.link_delay_ns
        if self.best is None:
            return arrival, "arrival"
        boot_ns = time_boot_ms * 1_000_000
        wrap = (1 << 32) * 1_000_000
        boot_ns += round((t_recv_ns + self.best.offset_ns - boot_ns) / wrap) * wrap  # uint32 ms wrapped
        stamp = round(boot_ns - self.best.offset_ns)
        if not -self.step_ns <= t_recv_ns - stamp <= self.max_age_ns:
            self.implausible += 1
            return arrival, "stale"
        return stamp, "timesync"


class AttitudeStream:
    """When to (re-)request ATTITUDE_QUATERNION: on each new autopilot, and again whenever it has not
    arrived for ``stall_s`` (ArduPilot forgets an interval set by MAV_CMD_SET_MESSAGE_INTERVAL when
    it reboots; a lost COMMAND_LONG is never retried by the autopilot), at most every ``stall_s``."""

    def __init__(self, rate_hz: float, stall_s: float = 1.0) -> None:
        self.rate_hz = rate_hz
        self.stall_s = max(stall_s, 5.0 / rate_hz) if rate_hz > 0 else stall_s
        self.last_rx_s = -math.inf
        self.last_request_s = -math.inf
        self.requests = 0

    def received(self, now_s: float) -> None:
        self.last_rx_s = now_s

    def request_due(self, now_s: float, new_autopilot: bool) -> bool:
        if self.rate_hz <= 0:
            return False
        if new_autopilot:
            return True
        stalled = now_s - self.last_rx_s > self.stall_s
        return stalled and now_s - self.last_request_s >= self.stall_s

    def requested(self, now_s: float) -> None:
        self.last_request_s = now_s
        self.requests += 1
