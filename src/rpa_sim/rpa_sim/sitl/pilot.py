"""The ground station and pilot of a SITL flight, and its judge's truth (sim only).

:class:`Pilot` is a :class:`~rpa_sim.sitl.mav.TruthLink` on SITL's SERIAL0: it records the true
state (``SIM_STATE``) next to what ArduPilot says of itself (HEARTBEAT mode and armed state,
EKF_STATUS_REPORT, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, STATUSTEXT) and flies the vehicle as a
GCS would: mode changes, arming, takeoff and position targets in GUIDED. Every wait has a timeout
and raises :class:`FlightError` with what it was waiting for and what it saw instead.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError

from rpa_sim.sitl.mav import TruthLink

MODE_NAMES = dict(mavutil.mode_mapping_acm)  # custom_mode -> name
COPTER_MODES = {v: k for k, v in MODE_NAMES.items()}  # name -> custom_mode
EKF_NAV_FLAGS = 0x33F
"""EKF_STATUS_REPORT flags a GPS-free flight needs: attitude, horizontal and vertical velocity,
horizontal position (relative and absolute), vertical position and the predicted horizontal
positions (ArduPilot's EKF3 reports exactly these once it fuses external navigation)."""
POS_ONLY = 0b110111111000 & ~(1 << 10)  # position + yaw (ignore velocity, acceleration, yaw rate)
POS_VEL = 0b110111000000 & ~(1 << 10)   # position + velocity feed-forward + yaw
MAV_FRAME_LOCAL_NED = 1


class FlightError(UserError):
    """The flight could not do what a scenario asked (timeout, refusal), in one line."""


@dataclass
class Event:
    t: float
    kind: str
    text: str


@dataclass
class FlightLog:
    """What the pilot saw, with wall times (s)."""

    events: list[Event] = field(default_factory=list)
    ekf: list[tuple[float, object]] = field(default_factory=list)
    local: list[tuple[float, np.ndarray]] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)


class Pilot(TruthLink):
    """See the module doc."""

    def __init__(self, url: str, reference: tuple[float, float, float], rate_hz: float = 50.0) -> None:
        super().__init__(url, reference, rate_hz=rate_hz, name="sitl-pilot", history_s=1800.0)
        self.log = FlightLog()
        self.ekf_flags = 0
        self.global_lat = 0
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self._cond = threading.Condition()
        self.yaw_hold_rad = 0.0

    # ---- the reader thread ---------------------------------------------------------------------
    def handle(self, m: object, t: float) -> None:
        super().handle(m, t)
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            mode, armed = MODE_NAMES.get(m.custom_mode, str(m.custom_mode)), bool(m.base_mode & 128)
            if not self.log.modes or self.log.modes[-1][1:] != (mode, armed):
                self.log.modes.append((t, mode, armed))
                self.log.events.append(Event(t, "mode", f"{mode}{' armed' if armed else ' disarmed'}"))
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = m.flags
            self.log.ekf.append((t, m))
        elif kind == "LOCAL_POSITION_NED":
            self.log.local.append((t, np.array([m.x, m.y, m.z])))
        elif kind == "GLOBAL_POSITION_INT":
            self.global_lat = m.lat
        elif kind == "STATUSTEXT":
            self.log.events.append(Event(t, "text", m.text))
        elif kind == "COMMAND_ACK":
            self.acks[m.command] = m.result
        elif kind == "PARAM_VALUE":
            self.params[m.param_id] = m.param_value
        with self._cond:
            self._cond.notify_all()

    def connect(self, timeout_s: float = 20.0) -> Pilot:
        super().connect(timeout_s)
        for msg_id, hz in ((mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 10.0),
                           (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
                           (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0)):
            self.stream(msg_id, hz)
        return self

    def set_origin(self, lat_deg: float, lon_deg: float, alt_m: float, timeout_s: float = 30.0) -> None:
        """SET_GPS_GLOBAL_ORIGIN (and SET_HOME_POSITION) until GLOBAL_POSITION_INT has a latitude, as a GCS
        does for a GPS-free vehicle (EKF3 ignores an origin that comes before it has initialised)."""
        deadline = time.monotonic() + timeout_s
        lat, lon, alt = round(lat_deg * 1e7), round(lon_deg * 1e7), round(alt_m * 1e3)
        while self.global_lat == 0:
            if time.monotonic() > deadline:
                raise FlightError(f"EKF3 took no origin in {timeout_s:g} s ({self._status()})")
            self.send(mavlink2.MAVLink_set_gps_global_origin_message(self.target[0], lat, lon, alt, 0))
            time.sleep(1.0)

    # ---- state ---------------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self.log.modes[-1][1] if self.log.modes else "?"

    @property
    def armed(self) -> bool:
        return bool(self.log.modes and self.log.modes[-1][2])

    def truth_ned(self) -> np.ndarray:
        s = self.history.latest()
        if s is None:
            raise FlightError("no SIM_STATE from SITL")
        return s.p_ned

    def texts_since(self, t: float) -> list[str]:
        return [e.text for e in self.log.events if e.kind == "text" and e.t >= t]

    def wait(self, ok: Callable[[], bool], timeout_s: float, what: str, seen: Callable[[], str] = lambda: "") -> float:
        """Wait until ``ok()``; the wall time it became true. FlightError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not ok():
                left = deadline - time.monotonic()
                if left <= 0:
                    extra = seen()
                    raise FlightError(f"timed out after {timeout_s:g} s waiting for {what}"
                                      + (f" ({extra})" if extra else ""))
                self._cond.wait(min(left, 0.2))
        return time.time()

    def _status(self) -> str:
        texts = self.texts_since(0)[-3:]
        return (f"mode {self.mode}, armed {self.armed}, EKF flags {self.ekf_flags:#06x}, "
                f"last texts: {' | '.join(texts) or 'none'}")

    # ---- commands ------------------------------------------------------------------------------
    def wait_navigation(self, timeout_s: float = 60.0) -> float:
        """Until EKF3 fuses external navigation (:data:`EKF_NAV_FLAGS`) and has an origin (a non-zero
        GLOBAL_POSITION_INT latitude)."""
        return self.wait(lambda: (self.ekf_flags & EKF_NAV_FLAGS) == EKF_NAV_FLAGS and self.global_lat != 0,
                         timeout_s, "EKF3 to navigate on external nav with an origin", self._status)

    def set_mode(self, name: str, timeout_s: float = 10.0) -> None:
        mode = COPTER_MODES[name]
        deadline = time.monotonic() + timeout_s
        while self.mode != name:
            self.send(mavlink2.MAVLink_set_mode_message(self.target[0], 1, mode))
            try:
                self.wait(lambda: self.mode == name, min(1.0, max(deadline - time.monotonic(), 0.01)), f"mode {name}")
            except FlightError:
                if time.monotonic() > deadline:
                    raise FlightError(f"ArduCopter did not enter {name} in {timeout_s:g} s "
                                      f"({self._status()})") from None

    def arm(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.armed:
            self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            try:
                self.wait(lambda: self.armed, 1.0, "arming")
            except FlightError:
                if time.monotonic() > deadline:
                    raise FlightError(f"ArduCopter refused to arm in {timeout_s:g} s ({self._status()})") from None

    def takeoff(self, height_m: float, timeout_s: float = 30.0) -> None:
        """GUIDED takeoff to ``height_m`` above where it is (ArduCopter: relative to home)."""
        self.yaw_hold_rad = math.radians(self.history.latest().yaw_deg) if self.history.latest() else 0.0
        z0 = self.truth_ned()[2]
        self.command_long(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m)
        self.wait(lambda: z0 - self.truth_ned()[2] >= height_m - 0.1, timeout_s, f"a climb to {height_m:g} m",
                  lambda: f"at {z0 - self.truth_ned()[2]:.2f} m; {self._status()}")

    def goto(self, ned: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """A GUIDED position target in the EKF's local NED frame (the pad's, on external nav), yaw held."""
        n, e, d = (float(v) for v in ned)
        vn, ve, vd = (0.0, 0.0, 0.0) if velocity is None else (float(v) for v in velocity)
        self.send(mavlink2.MAVLink_set_position_target_local_ned_message(
            0, self.target[0], 1, MAV_FRAME_LOCAL_NED, POS_ONLY if velocity is None else POS_VEL,
            n, e, d, vn, ve, vd, 0, 0, 0, self.yaw_hold_rad, 0))

    def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> None:
        """PARAM_SET until ArduPilot's PARAM_VALUE says ``value``."""
        deadline = time.monotonic() + timeout_s
        while self.params.get(name) != float(value):
            if time.monotonic() > deadline:
                raise FlightError(f"ArduPilot did not take {name} = {value:g}")
            self.send(mavlink2.MAVLink_param_set_message(self.target[0], 1, name.encode(), float(value),
                                                         mavlink2.MAV_PARAM_TYPE_REAL32))
            try:
                self.wait(lambda: self.params.get(name) == float(value), 1.0, f"{name} = {value:g}")
            except FlightError:
                continue

    def wait_disarmed(self, timeout_s: float) -> float:
        return self.wait(lambda: not self.armed, timeout_s, "touchdown and disarm",
                         lambda: f"height {-self.truth_ned()[2]:.2f} m; {self._status()}")
