"""The bridge's decisions, free of ROS and of I/O: which pose goes out, and as what.

:class:`VisionBridge` takes one pose at a time (a :class:`PoseSample`: ENU position,
FLU-in-ENU orientation, optional ROS covariance, header stamp) together with the
current ROS time and monotonic time, and returns a :class:`Decision`: either the
VISION_POSITION_ESTIMATE (and optional VISION_SPEED_ESTIMATE) contents in NED, or
the reason it was dropped. Every reason is counted.

Rules, in the order they are applied:

1. non-finite position or orientation -> ``not_finite``; a zero or far-from-unit
   quaternion -> ``bad_orientation``; an unexpected ``frame_id`` -> ``wrong_frame``;
   a zero stamp -> ``no_stamp``; a value MAVLink cannot carry (beyond float32, about
   3.4e38, in the position or in the covariance as it would go out) -> ``out_of_range``.
2. older than ``pose_timeout_s`` (ROS time minus header stamp) -> ``stale``; more
   than ``pose_timeout_s`` or ``max_future_s``, whichever is less, in the future ->
   ``future_stamp``; not newer than the last accepted pose -> ``out_of_order``. Nothing is
   ever sent twice, and nothing is sent without a new pose: a stale pose is never re-sent
   to keep the EKF fed. A dropped pose never becomes the ordering reference.
3. the link has no autopilot (when required) -> ``link_down``.
4. the rate cap (a token bucket: the average never exceeds ``rate_cap_hz`` and two
   sends are never closer than half a period) -> ``rate_cap``. This is the only drop
   that is expected in normal operation.

Covariance (``covariance_source``): ``message`` rotates the ROS covariance into NED
Euler terms (:mod:`rpa_mavlink_bridge.frames`) and falls back to the configured noise
when the message has none (PoseStamped), or has zeros, negative variances or
non-finite values on it: zeros would claim certainty. ``configured`` always uses the
configured noise; ``unknown`` sends MAVLink's "unknown" (NaN in the first element),
which makes ArduPilot use VISO_POS_M_NSE / VISO_YAW_M_NSE. A message covariance
that is not positive semi-definite (impossible cross terms) is repaired by
:func:`repair_covariance`: its variances are kept, its correlations are replaced by the
nearest valid ones. Every fallback and every repair is counted and comes back in
``Decision.covariance_note`` for the node to log.

:class:`StatusPairing` holds a pose until the VpsStatus of the same stamp arrived (or a
short wait passed), so the pose of a frame carries that frame's ``reset_counter``
whichever of the two messages arrives first. A VpsStatus stamped more than ``max_future_s``
ahead of the node clock is dropped (``status_future_stamp``): one such status would
otherwise "overtake" every later pose, and none would be matched.

A clock that steps back (a bag replayed again, ``/clock`` restarted, an NTP step) would leave
the ordering reference and the pairing stamps in the future, and every later pose would be
``out_of_order`` until the clock caught up. :meth:`VisionBridge.observe_clock` sees the ROS
time go back by more than ``CLOCK_STEP_BACK_S`` and resets both (counted as
``clock_steps_back``); the staleness rule is unchanged, so nothing older than
``pose_timeout_s`` on the new clock goes out.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from rpa_common import rotations
from rpa_mavlink_bridge import frames


class DropReason(StrEnum):
    NOT_FINITE = "not_finite"
    BAD_ORIENTATION = "bad_orientation"
    WRONG_FRAME = "wrong_frame"
    NO_STAMP = "no_stamp"
    OUT_OF_RANGE = "out_of_range"
    STALE = "stale"
    FUTURE_STAMP = "future_stamp"
    OUT_OF_ORDER = "out_of_order"
    LINK_DOWN = "link_down"
    RATE_CAP = "rate_cap"


EXPECTED_DROPS = frozenset({DropReason.RATE_CAP})
CLOCK_STEP_BACK_S = 0.5  # ROS time going back by more than this is a clock step, not jitter
COVARIANCE_SOURCES = ("message", "configured", "unknown")
FLOAT32_MAX = 3.4028234663852886e38  # the largest value a MAVLink float field can carry
_RANGE_DETAIL = "{where} beyond float32 (|value| > 3.4e38), which MAVLink cannot carry"
CORRELATION_FLOOR = 1e-6  # smallest eigenvalue of a repaired correlation matrix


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
    covariance_note: str = ""  # why the message's covariance was replaced or repaired ("" when it was not)
    detail: str = ""  # for a drop: what was wrong, for the log line


@dataclass(frozen=True)
class BridgeConfig:
    rate_cap_hz: float = 30.0
    pose_timeout_s: float = 0.3
    max_future_s: float = 1.0  # a VpsStatus (or pose) stamped further ahead of the node clock is dropped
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
        if not self.max_future_s > 0:
            raise ValueError("max_future_s must be positive")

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
    """The VPS reset counter for each pose: the status with the same stamp.

    ``lookup`` falls back, when the pose's own status never arrived, to the newest
    status older than the pose, else to the latest. ``seen`` stays False (and the
    counter 0) when no status ever arrived.
    """

    def __init__(self, history: int = 256) -> None:
        self._by_stamp: OrderedDict[int, int] = OrderedDict()
        self._history = history
        self.latest = 0
        self.latest_stamp_ns = -1
        self.seen = False

    def record(self, stamp_ns: int, counter: int) -> None:
        self.latest = int(counter) % 256
        self.latest_stamp_ns = max(self.latest_stamp_ns, stamp_ns)
        self.seen = True
        self._by_stamp[stamp_ns] = self.latest
        self._by_stamp.move_to_end(stamp_ns)
        while len(self._by_stamp) > self._history:
            self._by_stamp.popitem(last=False)

    def has(self, stamp_ns: int) -> bool:
        return stamp_ns in self._by_stamp

    def forget_stamps(self) -> None:
        """The clock stepped back: no stamp recorded so far compares with the new ones (the counter stays)."""
        self._by_stamp.clear()
        self.latest_stamp_ns = -1

    def lookup(self, stamp_ns: int) -> int:
        exact = self._by_stamp.get(stamp_ns)
        if exact is not None:
            return exact
        older = [(s, c) for s, c in self._by_stamp.items() if s < stamp_ns]
        return max(older)[1] if older else self.latest


@dataclass
class _Held:
    pose: PoseSample
    deadline_s: float
    t_in_s: float


class StatusPairing:
    """Poses wait (at most ``wait_s``, in arrival order) for the VpsStatus of their stamp.

    The VPS publishes a frame's status and its poses on different topics, so either can
    arrive first. A pose is released when its status has arrived, when a status of a
    later frame has arrived (its own was lost: topics keep their order), or when
    ``wait_s`` has passed. ``release`` returns ``(pose, matched, held_s)``; the bridge then
    looks its counter up by stamp. Poses leave in the order they came, so holding one
    never turns the next into ``out_of_order``.
    """

    def __init__(self, wait_s: float, tracker: ResetCounterTracker, max_held: int = 64,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.wait_s = wait_s
        self.tracker = tracker
        self.max_held = max_held
        self._clock = clock
        self._held: deque[_Held] = deque()

    def __len__(self) -> int:
        return len(self._held)

    def clear(self) -> int:
        """Drop every held pose (the clock stepped back: they are stamped on the old one); how many."""
        n = len(self._held)
        self._held.clear()
        return n

    def add(self, pose: PoseSample, now_s: float | None = None) -> None:
        now = self._clock() if now_s is None else now_s
        self._held.append(_Held(pose, now + self.wait_s, now))

    def release(self, now_s: float | None = None) -> list[tuple[PoseSample, bool, float]]:
        now = self._clock() if now_s is None else now_s
        out = []
        while self._held:
            h = self._held[0]
            matched = self.tracker.has(h.pose.stamp_ns)
            overtaken = self.tracker.latest_stamp_ns > h.pose.stamp_ns
            if not (matched or overtaken or now >= h.deadline_s or len(self._held) > self.max_held):
                break
            self._held.popleft()
            out.append((h.pose, matched, now - h.t_in_s))
        return out


def repair_covariance(c: np.ndarray, floor: float = CORRELATION_FLOOR) -> tuple[np.ndarray, str]:
    """A symmetric positive semi-definite version of ``c`` (n x n, positive diagonal), and what was wrong.

    The variances (the diagonal, which is what ArduPilot fuses) are kept exactly. When the
    cross terms are impossible, the correlation matrix ``R = D^-1/2 C D^-1/2`` has a negative
    eigenvalue: those eigenvalues are clipped to ``floor``, ``R`` is rescaled to a unit diagonal
    (still positive definite) and ``C' = D^1/2 R' D^1/2``. A non-symmetric matrix is replaced by
    its symmetric part first. Returns ``(c, "")`` for a valid covariance; raises ``ValueError``
    when the correlations cannot be computed (variances so small that they underflow).
    """
    c = np.asarray(c, dtype=float)
    problems = []
    sym = 0.5 * (c + c.T)
    d = np.sqrt(np.diag(sym))
    if np.max(np.abs(c - c.T)) > 1e-9 * float(np.max(np.diag(sym))):
        problems.append("not symmetric")
    with np.errstate(all="ignore"):
        r = sym / np.outer(d, d)
    if not np.all(np.isfinite(r)):
        raise ValueError("correlations not computable")
    w, v = np.linalg.eigh(r)
    if w.min() < -1e-9:
        problems.append(f"not positive semi-definite (correlation eigenvalue {w.min():.3g})")
        r = (v * np.maximum(w, floor)) @ v.T
        s = np.sqrt(np.diag(r))
        r = r / np.outer(s, s)
        sym = r * np.outer(d, d)
    return sym, "; ".join(problems)


def _beyond_float32(values: object) -> bool:
    """Any value a MAVLink float cannot carry (an overflow to inf included; NaN is MAVLink's "unknown")."""
    return any(abs(float(v)) > FLOAT32_MAX for v in values)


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
        self._last_now_ns: int | None = None
        self.last_clock_step_s = 0.0

    def on_status(self, stamp_ns: int, reset_counter: int, now_ros_ns: int | None = None) -> bool:
        """Record a VpsStatus; False (counted as ``status_future_stamp``) when it is stamped more than
        ``max_future_s`` ahead of ``now_ros_ns``: it is then never a pairing reference."""
        if now_ros_ns is not None:
            self.observe_clock(now_ros_ns)
            if stamp_ns - now_ros_ns > int(self.config.max_future_s * 1e9):
                self.counters["status_future_stamp"] += 1
                return False
        self.reset.record(stamp_ns, reset_counter)
        return True

    def observe_clock(self, now_ros_ns: int) -> float:
        """Follow the ROS time; when it went back by more than ``CLOCK_STEP_BACK_S``, reset the ordering and
        pairing references and return the step in seconds (else 0.0)."""
        last, self._last_now_ns = self._last_now_ns, now_ros_ns
        if last is None or last - now_ros_ns <= int(CLOCK_STEP_BACK_S * 1e9):
            return 0.0
        self.counters["clock_steps_back"] += 1
        self._last_accepted_ns = -1
        self._last_sent = None  # no speed from a pose of the old clock
        self.reset.forget_stamps()
        self.last_clock_step_s = (last - now_ros_ns) / 1e9
        return self.last_clock_step_s

    def process(self, pose: PoseSample, now_ros_ns: int, now_mono_s: float, link_ready: bool = True) -> Decision:
        self.counters["received"] += 1
        cfg = self.config
        self.observe_clock(now_ros_ns)
        reason = self._check_content(pose)
        if reason is not None:
            return self._drop(reason, _RANGE_DETAIL.format(where="position") if reason == DropReason.OUT_OF_RANGE
                              else "")
        p_ned = rotations.enu_to_ned(pose.position)
        roll, pitch, yaw = rotations.attitude_enu_to_ned(pose.orientation)
        cov, source, note = self._covariance(pose, (roll, pitch, yaw))
        packed = (math.nan,) + (0.0,) * 20 if cov is None else tuple(frames.pack_upper_triangle(cov))
        if _beyond_float32((*p_ned, roll, pitch, yaw, *packed)):
            where = "position" if _beyond_float32(p_ned) else "covariance"
            return replace(self._drop(DropReason.OUT_OF_RANGE, _RANGE_DETAIL.format(where=where)), covariance_note=note)
        reason, detail = self._check_time(pose, now_ros_ns, now_mono_s, link_ready)
        if reason is not None:
            return replace(self._drop(reason, detail), covariance_note=note)
        counter = self.reset.lookup(pose.stamp_ns)
        usec = pose.stamp_ns // 1000
        position = VisionPosition(usec, float(p_ned[0]), float(p_ned[1]), float(p_ned[2]),
                                  roll, pitch, yaw, packed, counter)
        pos_cov = None if cov is None else cov[:3, :3]
        speed = self._speed(pose.stamp_ns, p_ned, pos_cov, counter) if cfg.send_speed else None
        self._last_sent = _Sent(pose.stamp_ns, p_ned, pos_cov, counter)
        self.counters["sent"] += 1
        if speed is not None:
            self.counters["speed_sent"] += 1
        return Decision(position=position, speed=speed, covariance_from=source, covariance_note=note)

    # ------------------------------------------------------------ internals
    def _drop(self, reason: DropReason, detail: str = "") -> Decision:
        self.counters[f"dropped_{reason}"] += 1
        return Decision(dropped=reason, detail=detail)

    def _check_content(self, pose: PoseSample) -> DropReason | None:
        cfg = self.config
        values = (*pose.position, *pose.orientation)
        if not all(math.isfinite(v) for v in values):
            return DropReason.NOT_FINITE
        if _beyond_float32(pose.position):
            return DropReason.OUT_OF_RANGE
        if abs(math.sqrt(sum(q * q for q in pose.orientation)) - 1.0) > cfg.quaternion_norm_tolerance:
            return DropReason.BAD_ORIENTATION
        if cfg.expected_frame_id and pose.frame_id != cfg.expected_frame_id:
            return DropReason.WRONG_FRAME
        if pose.stamp_ns <= 0:
            return DropReason.NO_STAMP
        return None

    def _check_time(self, pose: PoseSample, now_ros_ns: int, now_mono_s: float,
                    link_ready: bool) -> tuple[DropReason | None, str]:
        cfg = self.config
        age_ns = now_ros_ns - pose.stamp_ns
        timeout_ns = int(cfg.pose_timeout_s * 1e9)
        if age_ns > timeout_ns:
            return DropReason.STALE, f"{age_ns * 1e-9:.3f} s old, limit {cfg.pose_timeout_s:g} s"
        if -age_ns > min(timeout_ns, int(cfg.max_future_s * 1e9)):
            return DropReason.FUTURE_STAMP, f"{-age_ns * 1e-9:.3f} s ahead of the node clock"
        if pose.stamp_ns <= self._last_accepted_ns:
            return DropReason.OUT_OF_ORDER, ""
        self._last_accepted_ns = pose.stamp_ns
        if cfg.require_autopilot and not link_ready:
            return DropReason.LINK_DOWN, ""
        if not self._cap.allow(now_mono_s):
            return DropReason.RATE_CAP, ""
        return None, ""

    def _covariance(self, pose: PoseSample, rpy: tuple[float, float, float]) -> tuple[np.ndarray | None, str, str]:
        source = self.config.covariance_source
        if source == "unknown":
            return None, "unknown", ""
        note = ""
        if source == "message" and pose.covariance is not None:
            c = np.asarray(pose.covariance, dtype=float)
            if c.size != 36:
                problem = f"{c.size} values instead of 36"
            elif not np.all(np.isfinite(c)):
                problem = "a non-finite value"
            elif not np.all(np.diag(c.reshape(6, 6)) > 0):
                problem = "a zero or negative variance"
            else:
                try:
                    fixed, what = repair_covariance(c.reshape(6, 6))
                except (ValueError, np.linalg.LinAlgError) as exc:
                    problem = str(exc)
                else:
                    if what:
                        self.counters["covariance_repaired"] += 1
                        note = f"message covariance {what}: repaired (variances kept)"
                    return frames.pose_covariance_enu_to_ned(fixed, rpy), "message", note
            self.counters["covariance_fallback"] += 1
            note = f"message covariance has {problem}: configured noise used instead"
        return self.config.configured_covariance(), "configured", note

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
        if _beyond_float32((*v, *cov9)):
            self.counters["speed_out_of_range"] += 1
            return None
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
