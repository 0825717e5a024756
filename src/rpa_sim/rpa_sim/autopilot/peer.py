"""A real pymavlink endpoint that plays the autopilot: for tests, benchmarks and ``sim_autopilot``.

:class:`AutopilotPeer` opens a ``pymavlink.mavutil`` connection (UDP by default,
bound to a free loopback port), speaks MAVLink 2 (optionally signed), sends
ArduCopter-like HEARTBEATs and records every message it decodes, with its arrival
time on the monotonic clock. It never imports the bridge's own code, so what it
decodes is an independent check of what the bridge sends.

As ArduPilot does, it answers MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_ACK, and streams
ATTITUDE_QUATERNION at the interval asked for, from ``attitude(t_ns)``: the truth at the
peer's clock ``t_ns``, level by default, sent ``attitude_latency_s`` late) and TIMESYNC
(``tc1`` = its boot time in ns). Its boot time is ``clock_ns() - boot_ns``, so a test knows
exactly which ROS time each ``time_boot_ms`` stands for.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

COPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                "LAND": 9, "POSHOLD": 16, "GUIDED_NOGPS": 20}


@dataclass
class Received:
    t_mono: float
    msg: object


class AutopilotPeer:
    """Plays ArduCopter on a MAVLink 2 link: heartbeats out, everything in recorded."""

    def __init__(self, url: str = "udpin:127.0.0.1:0", system_id: int = 1, component_id: int = 1,
                 heartbeat_rate_hz: float = 2.0, signing_key: bytes | None = None,
                 mode: str = "LOITER", armed: bool = False, confirm_origin: bool = False,
                 keep: int | None = None, on_message: Callable[[float, object], None] | None = None,
                 clock_ns: Callable[[], int] = time.time_ns,
                 attitude: Callable[[int], tuple[tuple[float, ...], tuple[float, ...]] | None] | None = None,
                 attitude_latency_s: float = 0.0) -> None:
        """``keep``: remember only the newest ``keep`` messages (None: all, as tests want; a long-running
        stand-in bounds its memory); ``on_message(t_mono, msg)`` is called for each one as it arrives.
        ``clock_ns``: the clock the peer's boot time runs on (ROS time: wall time, or the sim clock);
        ``attitude(t_ns) -> ((w, x, y, z) FRD in NED, (p, q, r) FRD rad/s)``, or None while the truth at
        ``t_ns`` is not known yet (it is asked again; a sample unknown for 1 s is skipped)."""
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.heartbeat_period_s = 1.0 / heartbeat_rate_hz
        self.signing_key = signing_key
        self.mode = mode
        self.armed = armed
        self.confirm_origin = confirm_origin
        self.heartbeats_enabled = True
        self.received: list[Received] | deque[Received] = [] if keep is None else deque(maxlen=keep)
        self.on_message = on_message
        self.clock_ns = clock_ns
        self._boot_ns: int | None = None
        self.attitude = attitude or (lambda _t: ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self.attitude_latency_s = attitude_latency_s
        self.answer_timesync = True
        self.intervals_us: dict[int, float] = {}  # message id -> interval asked for by SET_MESSAGE_INTERVAL
        self._att_next_ns: int | None = None
        self._outbox: list[tuple[float, int, object]] = []  # (send at, seq, message): the latency queue
        self._seq = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=component_id)
        # MAVLink 2 without touching pymavlink's process-global MAVLINK20 switch.
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=system_id, srcComponent=component_id)
        self.conn.mav.robust_parsing = True
        self.conn.first_byte = False
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    @property
    def bad_data(self) -> list[object]:
        return [r.msg for r in self.snapshot() if r.msg.get_type() == "BAD_DATA"]

    def start(self) -> AutopilotPeer:
        self._thread = threading.Thread(target=self._run, name="autopilot-peer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.conn.close()

    def __enter__(self) -> AutopilotPeer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def send(self, msg: object) -> None:
        with self._lock:
            self.conn.mav.send(msg)

    def snapshot(self) -> list[Received]:
        with self._lock:
            return list(self.received)

    def messages(self, mtype: str) -> list[object]:
        return [r.msg for r in self.snapshot() if r.msg.get_type() == mtype]

    def timed(self, mtype: str) -> list[Received]:
        return [r for r in self.snapshot() if r.msg.get_type() == mtype]

    def clear(self) -> None:
        with self._lock:
            self.received.clear()

    def wait_for(self, mtype: str, count: int = 1, timeout_s: float = 5.0,
                 where: Callable[[object], bool] | None = None) -> list[object]:
        """Wait until ``count`` messages of ``mtype`` (matching ``where``) arrived; return them all."""
        deadline = time.monotonic() + timeout_s
        while True:
            got = [m for m in self.messages(mtype) if where is None or where(m)]
            if len(got) >= count or time.monotonic() > deadline:
                return got
            time.sleep(0.01)

    @property
    def boot_ns(self) -> int | None:
        """The clock time the peer "booted" at: a second before it first read its clock running (a sim
        clock reads 0 until /clock starts), so boot times are never 0; None until then."""
        if self._boot_ns is None:
            now = self.clock_ns()
            if now > 0:
                self._boot_ns = now - 1_000_000_000
        return self._boot_ns

    def boot_ms(self, t_ns: int) -> int:
        """The peer's ``time_boot_ms`` at its clock's ``t_ns``."""
        return (t_ns - self.boot_ns) // 1_000_000

    def ros_ns_of_boot_ms(self, time_boot_ms: int) -> int:
        """The clock time a ``time_boot_ms`` of this peer stands for (the truth a bridge's stamp is judged by)."""
        return self.boot_ns + time_boot_ms * 1_000_000

    def forget_intervals(self) -> None:
        """Stop every stream asked for (as a rebooted ArduPilot does)."""
        self.intervals_us.clear()

    def reboot(self) -> None:
        """As a rebooted autopilot: boot time from 1 s again, and no stream asked for."""
        self.forget_intervals()
        self._boot_ns = None

    def heartbeat(self) -> object:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return mavlink2.MAVLink_heartbeat_message(
            type=mavlink2.MAV_TYPE_QUADROTOR, autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=base,
            custom_mode=COPTER_MODES[self.mode], system_status=mavlink2.MAV_STATE_STANDBY, mavlink_version=3)

    def _run(self) -> None:
        next_hb = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats_enabled and now >= next_hb:
                self.send(self.heartbeat())
                next_hb = now + self.heartbeat_period_s
            self._stream_attitude(now)
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.005 if self._streaming() else 0.02)
            except OSError:
                if self._stop.is_set():
                    return
                raise
            if m is None:
                continue
            t = time.monotonic()
            with self._lock:
                self.received.append(Received(t, m))
            if self.on_message is not None:
                self.on_message(t, m)
            if self.confirm_origin and m.get_type() == "SET_GPS_GLOBAL_ORIGIN":
                self.send(mavlink2.MAVLink_gps_global_origin_message(
                    latitude=m.latitude, longitude=m.longitude, altitude=m.altitude, time_usec=m.time_usec))
            self._answer(m)

    def _answer(self, m: object) -> None:
        mtype = m.get_type()
        if mtype == "TIMESYNC" and m.tc1 == 0 and self.answer_timesync and self.boot_ns is not None:
            self.send(mavlink2.MAVLink_timesync_message(tc1=self.clock_ns() - self.boot_ns, ts1=m.ts1))
        elif mtype == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(m.param1), float(m.param2)
            if interval > 0:
                self.intervals_us[msg_id] = interval
            else:
                self.intervals_us.pop(msg_id, None)
            self.send(mavlink2.MAVLink_command_ack_message(
                command=m.command, result=mavlink2.MAV_RESULT_ACCEPTED))

    def _streaming(self) -> bool:
        return mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION in self.intervals_us or bool(self._outbox)

    def _stream_attitude(self, now_mono: float) -> None:
        """ATTITUDE_QUATERNION on a grid of the peer's clock at the interval asked for, each sent
        ``attitude_latency_s`` after its instant."""
        interval_us = self.intervals_us.get(mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
        if interval_us is None or self.boot_ns is None:
            self._att_next_ns = None
        else:
            step = max(1, round(interval_us / 1000)) * 1_000_000  # whole milliseconds, as time_boot_ms
            now_ns = self.clock_ns()
            if self._att_next_ns is None:
                self._att_next_ns = self.ros_ns_of_boot_ms(self.boot_ms(now_ns))
            while self._att_next_ns <= now_ns:
                truth = self.attitude(self._att_next_ns)
                if truth is None:
                    if now_ns - self._att_next_ns < 1_000_000_000:
                        break  # not known yet: asked again next time
                else:
                    (w, x, y, z), (p, q, r) = truth
                    heapq.heappush(self._outbox, (now_mono + self.attitude_latency_s, next(self._seq),
                                                  mavlink2.MAVLink_attitude_quaternion_message(
                                                      time_boot_ms=self.boot_ms(self._att_next_ns) & 0xFFFFFFFF,
                                                      q1=w, q2=x, q3=y, q4=z, rollspeed=p, pitchspeed=q, yawspeed=r,
                                                      repr_offset_q=[0.0, 0.0, 0.0, 0.0])))
                self._att_next_ns += step
        while self._outbox and self._outbox[0][0] <= now_mono:
            self.send(heapq.heappop(self._outbox)[2])
