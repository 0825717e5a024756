"""The sim's own MAVLink clients of SITL (sim only): the truth reader and the ground station.

:class:`MavClient` is a pymavlink connection (MAVLink 2, without pymavlink's process-global
switch) with one reader thread that hands every message to :meth:`MavClient.handle`.
:class:`TruthLink` asks its link for ``SIM_STATE`` and keeps the true vehicle state
(:class:`rpa_sim.sitl.truth.TruthHistory`) relative to a reference point (the pad's centre).
"""

from __future__ import annotations

import contextlib
import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError

from rpa_sim.sitl.truth import SIM_STATE_ID, TruthFilter, TruthHistory, state_from_sim_state

CONNECT_TIMEOUT_S = 20.0


class MavClient:
    """A MAVLink 2 client on ``url`` (``tcp:HOST:PORT``) with a reader thread (see the module doc)."""

    def __init__(self, url: str, system_id: int = 255, component_id: int = 190, name: str = "sitl-client") -> None:
        self.url = url
        self.name = name
        self.system_id = system_id
        self.component_id = component_id
        self.conn = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors: list[str] = []
        self.last_heartbeat: object | None = None
        self.target = (1, 1)
        self.streams: dict[int, float] = {}  # message id -> rate (Hz) asked for, re-asked until it flows
        self._seen: dict[int, float] = {}
        self._asked: dict[int, float] = {}

    def connect(self, timeout_s: float = CONNECT_TIMEOUT_S) -> MavClient:
        deadline = time.monotonic() + timeout_s
        last = ""
        while time.monotonic() < deadline:
            try:
                conn = mavutil.mavlink_connection(self.url, source_system=self.system_id,
                                                  source_component=self.component_id, retries=1, autoreconnect=True)
                break
            except OSError as exc:
                last = str(exc)
                time.sleep(0.2)
        else:
            raise UserError(f"{self.name}: cannot connect to SITL at {self.url}: {last}")
        conn.mav = mavlink2.MAVLink(conn, srcSystem=self.system_id, srcComponent=self.component_id)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn = conn
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # a dead link is recorded, the thread goes on
                self.errors.append(f"{type(exc).__name__}: {exc}")
                self._stop.wait(0.2)
                continue
            if m is None:
                continue
            t = time.time()
            try:
                self._seen[m.get_msgId()] = t
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    self.last_heartbeat = m
                    self.target = (m.get_srcSystem(), 1)
                    self._keep_streams(t)
                self.handle(m, t)
            except Exception as exc:  # a handler bug must not end the reader silently
                self.errors.append(f"handler {type(exc).__name__}: {exc}")

    def handle(self, m: object, t: float) -> None:
        """Called in the reader thread for every message, with its arrival wall time."""

    def stream(self, msg_id: int, rate_hz: float) -> None:
        """Ask for ``msg_id`` at ``rate_hz``, and again (on a heartbeat) while it does not arrive: an
        interval asked for before SITL is ready, or before a reboot, is forgotten."""
        self.streams[msg_id] = rate_hz
        self._asked[msg_id] = time.time()
        self.set_message_interval(msg_id, rate_hz)

    def _keep_streams(self, now: float) -> None:
        for msg_id, hz in self.streams.items():
            late = max(2.0, 3.0 / hz)
            if now - self._seen.get(msg_id, 0.0) > late and now - self._asked.get(msg_id, 0.0) > 2.0:
                self._asked[msg_id] = now
                self.set_message_interval(msg_id, hz)

    def send(self, msg: object) -> None:
        with self._lock:
            self.conn.mav.send(msg)

    def command_long(self, command: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.send(mavlink2.MAVLink_command_long_message(*self.target, command, 0, *p))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz if rate_hz > 0 else -1)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.conn is not None:
            with contextlib.suppress(Exception):
                self.conn.close()


class TruthLink(MavClient):
    """The true vehicle state from ``SIM_STATE`` at ``rate_hz``, in metres NED of ``reference``
    (lat, lon in deg, alt AMSL in m): :attr:`history`."""

    def __init__(self, url: str, reference: tuple[float, float, float], rate_hz: float = 50.0,
                 name: str = "sitl-truth", history_s: float = 80.0, **kw: object) -> None:
        super().__init__(url, name=name, **kw)  # type: ignore[arg-type]
        self.reference = (reference[0] * 1e7, reference[1] * 1e7, float(reference[2]))
        self.rate_hz = rate_hz
        self.history = TruthHistory(maxlen=int(history_s * rate_hz) + 1)
        self._filter = TruthFilter()

    def connect(self, timeout_s: float = CONNECT_TIMEOUT_S) -> TruthLink:
        super().connect(timeout_s)
        self.stream(SIM_STATE_ID, self.rate_hz)
        return self

    def handle(self, m: object, t: float) -> None:
        if m.get_type() == "SIM_STATE":
            self.history.add(state_from_sim_state(m, t, self.reference, self._filter))
