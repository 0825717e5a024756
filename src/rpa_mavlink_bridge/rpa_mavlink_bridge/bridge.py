"""The bridge's decisions, free of ROS and of I/O: which pose goes out, and as what.

:class:`VisionBridge` takes one pose at a time (a :class:`PoseSample`: ENU position,
FLU-in-ENU orientation, optional ROS covariance, header stamp) together with the
current ROS time and monotonic time, and returns a :class:`Decision`: either the
VISION_POSITION_ESTIMATE (and optional VISION_SPEED_ESTIMATE) contents in NED, or
the reason it was dropped. Every reason is counted.

Rules, in the order they are applied:

1. non-finite position or orientation -> ``not_finite``; a zero or far-from-unit
   quaternion -> ``bad_orientation``; an unexpected ``frame_id`` -> ``wrong_frame``;
   a zero stamp -> ``no_stamp``.
2. older than ``pose_timeout_s`` (ROS time minus header stamp) -> ``stale``; more
   than ``pose_timeout_s`` in the future -> ``future_stamp``; not newer than the last
   accepted pose -> ``out_of_order``. Nothing is ever sent twice, and nothing is sent
   without a new pose: a stale pose is never re-sent to keep the EKF fed.
3. the link has no autopilot (when required) -> ``link_down``.
4. the rate cap (a token bucket: the average never exceeds ``rate_cap_hz`` and two
   sends are never closer than half a period) -> ``rate_cap``. This is the only drop
   that is expected in normal operation.

Covariance (``covariance_source``): ``message`` rotates the ROS covariance into NED
Euler terms (:mod:`rpa_mavlink_bridge.frames`) and falls back to the configured noise
when the message has none (PoseStamped), or has zeros, negative variances or
non-finite values on it: zeros would claim certainty. ``configured`` always uses the
configured noise; ``unknown`` sends MAVLink's "unknown" (NaN in the first element),
which makes ArduPilot use VISO_POS_M_NSE / VISO_YAW_M_NSE.
"""

from __future__ import annotations

import math
from collections import OrderedDict, defaultdict
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from rpa_mavlink_bridge import frames


class DropReason(StrEnum):
    NOT_FINITE = "not_finite"
    BAD_ORIENTATION = "bad_orientation"
    WRONG_FRAME = "wrong_frame"
    NO_STAMP = "no_stamp"
    STALE = "stale"
    FUTURE_STAMP = "future_stamp"
    OUT_OF_ORDER = "out_of_order"
    LINK_DOWN = "link_down"
    RATE_CAP = "rate_cap"


EXPECTED_DROPS = frozenset({DropReason.RATE_CAP})
COVARIANCE_SOURCES = ("message", "configured", "unknown")


@dataclass(frozen=True)
class PoseSample:
    """One input pose, as the node read it from a ROS message (no ROS types)."""

    stamp_ns: int
    frame_id: str
    position: tuple[float, float, float]  # ENU, metres
    orientation: tuple[float, float, float, float]  # (x, y, z, w), FLU body in ENU world
    covariance: tuple[float, ...] | None = None  # 36 values, ROS row-major; None when not given


@dataclass(frozen=True)
class VisionPosition:
    """The fields of one VISION_POSITION_ESTIMATE (NED, FRD, radians)."""

    usec: int
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    covariance: tuple[float, ...]  # 21: upper triangle, row-major
    reset_counter: int


@dataclass(frozen=True)
class VisionSpeed:
    """The fields of one VISION_SPEED_ESTIMATE (NED, m/s)."""

    usec: int
    x: float
    y: float
    z: float
    covariance: tuple[float, ...]  # 9: full 3x3, row-major
    reset_counter: int


@dataclass(frozen=True)
class Decision:
    position: VisionPosition | None = None
    speed: VisionSpeed | None = None
    dropped: DropReason | None = None
    covariance_from: str = ""  # "message", "configured" or "unknown"


@dataclass(frozen=True)
class BridgeConfig:
    rate_cap_hz: float = 30.0
    pose_timeout_s: float = 0.3
    expected_frame_id: str = "map"  # "" accepts any frame
    covariance_source: str = "message"
    position_noise_m: float = 0.05
    roll_pitch_noise_rad: float = math.radians(2.0)
    yaw_noise_rad: float = math.radians(3.0)
    send_speed: bool = False
    require_autopilot: bool = True
    quaternion_norm_tolerance: float = 0.01

    def __post_init__(self) -> None:
        if self.covariance_source not in COVARIANCE_SOURCES:
            raise ValueError(f"covariance_source must be one of {COVARIANCE_SOURCES}")
        if not self.rate_cap_hz > 0:
            raise ValueError("rate_cap_hz must be positive")
        if not self.pose_timeout_s > 0:
            raise ValueError("pose_timeout_s must be positive")

    def configured_covariance(self) -> np.ndarray:
        """6x6 NED (x, y, z, roll, pitch, yaw) covariance from the configured 1-sigma noise."""
        p, rp, y = self.position_noise_m ** 2, self.roll_pitch_noise_rad ** 2, self.yaw_noise_rad ** 2
        return np.diag([p, p, p, rp, rp, y])


class RateCap:
    """Token bucket: ``rate_hz`` tokens per second, room for ``burst`` tokens.

    A burst of 1.5 carries the fractional remainder between inputs, so 100 Hz input
    capped at 30 Hz goes out at 30 Hz (a plain minimum interval would give 25 Hz).
    The average never exceeds ``rate_hz``, and two sends are never closer than
    ``(burst - 1) / rate_hz`` seconds (half a period).
    """

    def __init__(self, rate_hz: float, burst: float = 1.5) -> None:
        self.rate_hz = rate_hz
        self.burst = burst
        self._tokens = burst
        self._t: float | None = None

    def allow(self, now_s: float) -> bool:
        if self._t is not None:
            self._tokens = min(self.burst, self._tokens + (now_s - self._t) * self.rate_hz)
        self._t = now_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class ResetCounterTracker:
    """The VPS reset counter for each pose: the status with the same stamp, else the latest.

    Matching by stamp means a pose published just before its own status message still
    carries that frame's counter once the status has arrived; otherwise the latest one
    is used. ``seen`` stays False (and the counter 0) when no status ever arrived.
    """

    def __init__(self, history: int = 64) -> None:
        self._by_stamp: OrderedDict[int, int] = OrderedDict()
        self._history = history
        self.latest = 0
        self.seen = False

    def record(self, stamp_ns: int, counter: int) -> None:
        self.latest = int(counter) % 256
        self.seen = True
        self._by_stamp[stamp_ns] = self.latest
        while len(self._by_stamp) > self._history:
            self._by_stamp.popitem(last=False)

    def lookup(self, stamp_ns: int) -> int:
        return self._by_stamp.get(stamp_ns, self.latest)


@dataclass
class _Sent:
    stamp_ns: int
    position_ned: np.ndarray
    position_cov_ned: np.ndarray | None
    reset_counter: int


@dataclass
class VisionBridge:
    """Pose in, MAVLink fields (or a counted drop reason) out."""

    config: BridgeConfig = field(default_factory=BridgeConfig)
    counters: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def __post_init__(self) -> None:
        self.reset = ResetCounterTracker()
        self._cap = RateCap(self.config.rate_cap_hz)
        self._last_accepted_ns = -1
        self._last_sent: _Sent | None = None

    def on_status(self, stamp_ns: int, reset_counter: int) -> None:
        self.reset.record(stamp_ns, reset_counter)

    def process(self, pose: PoseSample, now_ros_ns: int, now_mono_s: float, link_ready: bool = True) -> Decision:
        self.counters["received"] += 1
        reason = self._check(pose, now_ros_ns, now_mono_s, link_ready)
        if reason is not None:
            self.counters[f"dropped_{reason}"] += 1
            return Decision(dropped=reason)
        cfg = self.config
        p_ned = frames.enu_to_ned(pose.position)
        roll, pitch, yaw = frames.attitude_enu_to_ned(pose.orientation)
        cov, source = self._covariance(pose, (roll, pitch, yaw))
        counter = self.reset.lookup(pose.stamp_ns)
        usec = pose.stamp_ns // 1000
        packed = (math.nan,) + (0.0,) * 20 if cov is None else tuple(frames.pack_upper_triangle(cov))
        position = VisionPosition(usec, float(p_ned[0]), float(p_ned[1]), float(p_ned[2]),
                                  roll, pitch, yaw, packed, counter)
        pos_cov = None if cov is None else cov[:3, :3]
        speed = self._speed(pose.stamp_ns, p_ned, pos_cov, counter) if cfg.send_speed else None
        self._last_sent = _Sent(pose.stamp_ns, p_ned, pos_cov, counter)
        self.counters["sent"] += 1
        if speed is not None:
            self.counters["speed_sent"] += 1
        return Decision(position=position, speed=speed, covariance_from=source)

    # ------------------------------------------------------------ internals
    def _check(self, pose: PoseSample, now_ros_ns: int, now_mono_s: float, link_ready: bool) -> DropReason | None:
        cfg = self.config
        values = (*pose.position, *pose.orientation)
        if not all(math.isfinite(v) for v in values):
            return DropReason.NOT_FINITE
        if abs(math.sqrt(sum(q * q for q in pose.orientation)) - 1.0) > cfg.quaternion_norm_tolerance:
            return DropReason.BAD_ORIENTATION
        if cfg.expected_frame_id and pose.frame_id != cfg.expected_frame_id:
            return DropReason.WRONG_FRAME
        if pose.stamp_ns <= 0:
            return DropReason.NO_STAMP
        age_ns = now_ros_ns - pose.stamp_ns
        timeout_ns = int(cfg.pose_timeout_s * 1e9)
        if age_ns > timeout_ns:
            return DropReason.STALE
        if -age_ns > timeout_ns:
            return DropReason.FUTURE_STAMP
        if pose.stamp_ns <= self._last_accepted_ns:
            return DropReason.OUT_OF_ORDER
        self._last_accepted_ns = pose.stamp_ns
        if cfg.require_autopilot and not link_ready:
            return DropReason.LINK_DOWN
        if not self._cap.allow(now_mono_s):
            return DropReason.RATE_CAP
        return None

    def _covariance(self, pose: PoseSample, rpy: tuple[float, float, float]) -> tuple[np.ndarray | None, str]:
        source = self.config.covariance_source
        if source == "unknown":
            return None, "unknown"
        if source == "message" and pose.covariance is not None:
            c = np.asarray(pose.covariance, dtype=float)
            if c.size == 36 and np.all(np.isfinite(c)) and np.all(np.diag(c.reshape(6, 6)) > 0):
                return frames.pose_covariance_enu_to_ned(c, rpy), "message"
            self.counters["covariance_fallback"] += 1
        return self.config.configured_covariance(), "configured"

    def _speed(self, stamp_ns: int, p_ned: np.ndarray, pos_cov: np.ndarray | None, counter: int) -> VisionSpeed | None:
        prev = self._last_sent
        if prev is None or prev.reset_counter != counter:
            return None
        dt = (stamp_ns - prev.stamp_ns) * 1e-9
        if not 0 < dt <= self.config.pose_timeout_s:
            return None
        v = (p_ned - prev.position_ned) / dt
        if pos_cov is None or prev.position_cov_ned is None:
            cov9 = (math.nan,) + (0.0,) * 8
        else:
            cov9 = tuple(float(x) for x in ((pos_cov + prev.position_cov_ned) / dt ** 2).ravel())
        return VisionSpeed(stamp_ns // 1000, float(v[0]), float(v[1]), float(v[2]), cov9, counter)


@dataclass(frozen=True)
class Origin:
    """The EKF origin (and home) to announce when no GPS provides one."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float  # AMSL

    def __post_init__(self) -> None:
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ValueError(f"origin latitude {self.latitude_deg} outside [-90, 90]")
        if not -180.0 <= self.longitude_deg <= 180.0:
            raise ValueError(f"origin longitude {self.longitude_deg} outside [-180, 180]")


class OriginAnnouncer:
    """When to (re)send SET_GPS_GLOBAL_ORIGIN + SET_HOME_POSITION.

    On each (re)detection of the autopilot: at once, then every ``retry_period_s``
    until the autopilot reports GPS_GLOBAL_ORIGIN (it does once its EKF accepted an
    origin) or ``max_attempts`` sends were made. ArduPilot ignores an origin while
    its EKF is not ready yet, and once one is set, so repeating is harmless.
    """

    def __init__(self, retry_period_s: float = 5.0, max_attempts: int = 10) -> None:
        self.retry_period_s = retry_period_s
        self.max_attempts = max_attempts
        self.attempts = 0
        self.confirmed = False
        self._armed = False
        self._next = 0.0

    def on_autopilot(self, now_s: float) -> None:
        self.attempts = 0
        self.confirmed = False
        self._armed = True
        self._next = now_s

    def due(self, now_s: float) -> bool:
        return self._armed and not self.confirmed and self.attempts < self.max_attempts and now_s >= self._next

    def sent(self, now_s: float) -> None:
        self.attempts += 1
        self._next = now_s + self.retry_period_s

    def confirm(self) -> None:
        self.confirmed = True
