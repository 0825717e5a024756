"""A real pymavlink endpoint that plays the autopilot: for tests, benchmarks and ``sim_autopilot``.

:class:`AutopilotPeer` opens a ``pymavlink.mavutil`` connection (UDP by default,
bound to a free loopback port), speaks MAVLink 2 (optionally signed), sends
ArduCopter-like HEARTBEATs and records every message it decodes, with its arrival
time on the monotonic clock. It never imports the bridge's own code, so what it
decodes is an independent check of what the bridge sends.
"""

from __future__ import annotations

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
                 keep: int | None = None, on_message: Callable[[float, object], None] | None = None) -> None:
        """``keep``: remember only the newest ``keep`` messages (None: all, as tests want; a long-running
        stand-in bounds its memory); ``on_message(t_mono, msg)`` is called for each one as it arrives."""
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
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.02)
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
