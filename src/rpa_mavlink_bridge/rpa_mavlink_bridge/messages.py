"""pymavlink messages <-> the bridge's plain values (no ROS, no I/O).

Outgoing: VISION_POSITION_ESTIMATE, VISION_SPEED_ESTIMATE, SET_GPS_GLOBAL_ORIGIN,
SET_HOME_POSITION and MAV_CMD_SET_MESSAGE_INTERVAL requests, built from
:mod:`rpa_mavlink_bridge.bridge` values.

Incoming: what the autopilot reports (HEARTBEAT, EKF_STATUS_REPORT,
LOCAL_POSITION_NED, STATUSTEXT) decoded into frozen dataclasses, with flight-mode,
severity and EKF-flag names taken from the ardupilotmega dialect's own enums.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.rotations import ned_to_enu

from rpa_mavlink_bridge.bridge import Origin, VisionPosition, VisionSpeed
from rpa_mavlink_bridge.landing import LandingTarget

_COPTER_TYPES = frozenset({
    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_TYPE_HEXAROTOR, mavlink2.MAV_TYPE_OCTOROTOR,
    mavlink2.MAV_TYPE_TRICOPTER, mavlink2.MAV_TYPE_HELICOPTER, mavlink2.MAV_TYPE_COAXIAL,
    mavlink2.MAV_TYPE_DODECAROTOR, mavlink2.MAV_TYPE_DECAROTOR,
})
_PLANE_TYPES = frozenset({
    mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_TYPE_VTOL_DUOROTOR, mavlink2.MAV_TYPE_VTOL_QUADROTOR,
    mavlink2.MAV_TYPE_VTOL_TILTROTOR,
})
_ROVER_TYPES = frozenset({mavlink2.MAV_TYPE_GROUND_ROVER, mavlink2.MAV_TYPE_SURFACE_BOAT})


def _enum_name(enum: str, value: int, prefix: str) -> str | None:
    entry = mavlink2.enums.get(enum, {}).get(value)
    if entry is None or entry.name.endswith("_ENUM_END"):
        return None
    return entry.name.removeprefix(prefix)


# ---------------------------------------------------------------- outgoing
def vision_position_estimate(p: VisionPosition) -> object:
    return mavlink2.MAVLink_vision_position_estimate_message(
        usec=p.usec, x=p.x, y=p.y, z=p.z, roll=p.roll, pitch=p.pitch, yaw=p.yaw,
        covariance=list(p.covariance), reset_counter=p.reset_counter)


def vision_speed_estimate(s: VisionSpeed) -> object:
    return mavlink2.MAVLink_vision_speed_estimate_message(
        usec=s.usec, x=s.x, y=s.y, z=s.z, covariance=list(s.covariance), reset_counter=s.reset_counter)


def set_gps_global_origin(target_system: int, origin: Origin, time_usec: int) -> object:
    return mavlink2.MAVLink_set_gps_global_origin_message(
        target_system=target_system, latitude=round(origin.latitude_deg * 1e7),
        longitude=round(origin.longitude_deg * 1e7), altitude=round(origin.altitude_m * 1000.0),
        time_usec=time_usec)


def set_home_position(target_system: int, origin: Origin, time_usec: int) -> object:
    """Home at the origin itself (local position 0, 0, 0), level, no approach vector."""
    return mavlink2.MAVLink_set_home_position_message(
        target_system=target_system, latitude=round(origin.latitude_deg * 1e7),
        longitude=round(origin.longitude_deg * 1e7), altitude=round(origin.altitude_m * 1000.0),
        x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0], approach_x=0.0, approach_y=0.0, approach_z=0.0,
        time_usec=time_usec)


def set_message_interval(target_system: int, target_component: int, message_id: int, rate_hz: float) -> object:
    """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (rate 0 leaves the autopilot's default alone)."""
    interval_us = -1.0 if rate_hz < 0 else (0.0 if rate_hz == 0 else 1e6 / rate_hz)
    return mavlink2.MAVLink_command_long_message(
        target_system=target_system, target_component=target_component,
        command=mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0,
        param1=float(message_id), param2=interval_us, param3=0, param4=0, param5=0, param6=0, param7=0)


def timesync_request(now_ns: int) -> object:
    """TIMESYNC asking for the autopilot's time: ``tc1 = 0``, ``ts1`` = our time (ns)."""
    return mavlink2.MAVLink_timesync_message(tc1=0, ts1=int(now_ns))


def timesync_answer(request: object, now_ns: int) -> object:
    """Our answer to the autopilot's TIMESYNC request: ``tc1`` = our time, ``ts1`` echoed."""
    return mavlink2.MAVLink_timesync_message(tc1=int(now_ns), ts1=int(request.ts1))


def landing_target(t: LandingTarget) -> object:
    return mavlink2.MAVLink_landing_target_message(
        time_usec=t.time_usec, target_num=t.target_num, frame=t.frame, angle_x=t.angle_x, angle_y=t.angle_y,
        distance=t.distance, size_x=t.size_x, size_y=t.size_y, x=t.x, y=t.y, z=t.z, q=list(t.q_wxyz),
        type=t.type, position_valid=t.position_valid)


# ---------------------------------------------------------------- incoming
@dataclass(frozen=True)
class Attitude:
    """ATTITUDE_QUATERNION as it came: FRD body in NED (w, x, y, z), FRD rates (rad/s), boot time (ms)."""

    time_boot_ms: int
    q_wxyz: tuple[float, float, float, float]
    rates_frd: tuple[float, float, float]


def attitude_quaternion(msg: object) -> Attitude:
    m = msg
    return Attitude(int(m.time_boot_ms), (m.q1, m.q2, m.q3, m.q4), (m.rollspeed, m.pitchspeed, m.yawspeed))


@dataclass(frozen=True)
class HeartbeatInfo:
    system_id: int
    component_id: int
    vehicle_type: int
    autopilot_type: int
    mode: str
    custom_mode: int
    armed: bool
    system_status: int
    system_status_name: str


def mode_name(vehicle_type: int, autopilot: int, base_mode: int, custom_mode: int) -> str:
    """ArduPilot flight-mode name (``LOITER``, ``GUIDED_NOGPS``...) or ``Mode(N)``."""
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA and base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        for types, enum, prefix in ((_COPTER_TYPES, "COPTER_MODE", "COPTER_MODE_"),
                                    (_PLANE_TYPES, "PLANE_MODE", "PLANE_MODE_"),
                                    (_ROVER_TYPES, "ROVER_MODE", "ROVER_MODE_"),
                                    ({mavlink2.MAV_TYPE_SUBMARINE}, "SUB_MODE", "SUB_MODE_")):
            if vehicle_type in types:
                name = _enum_name(enum, custom_mode, prefix)
                if name is not None:
                    return name
    return f"Mode({custom_mode})"


def heartbeat_info(msg: object) -> HeartbeatInfo:
    m = msg
    return HeartbeatInfo(
        system_id=m.get_srcSystem(), component_id=m.get_srcComponent(), vehicle_type=m.type,
        autopilot_type=m.autopilot, mode=mode_name(m.type, m.autopilot, m.base_mode, m.custom_mode),
        custom_mode=m.custom_mode, armed=bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
        system_status=m.system_status,
        system_status_name=_enum_name("MAV_STATE", m.system_status, "MAV_STATE_") or str(m.system_status))


@dataclass(frozen=True)
class EkfStatus:
    flags: int
    flags_set: tuple[str, ...]
    velocity_variance: float
    pos_horiz_variance: float
    pos_vert_variance: float
    compass_variance: float
    terrain_alt_variance: float
    airspeed_variance: float


def ekf_flag_names(flags: int) -> tuple[str, ...]:
    names = []
    for value, entry in sorted(mavlink2.enums["EKF_STATUS_FLAGS"].items()):
        if value and value & (value - 1) == 0 and flags & value and not entry.name.endswith("_ENUM_END"):
            names.append(entry.name)
    return tuple(names)


def ekf_status(msg: object) -> EkfStatus:
    m = msg
    return EkfStatus(m.flags, ekf_flag_names(m.flags), m.velocity_variance, m.pos_horiz_variance,
                     m.pos_vert_variance, m.compass_variance, m.terrain_alt_variance,
                     getattr(m, "airspeed_variance", 0.0))


@dataclass(frozen=True)
class LocalPosition:
    time_boot_ms: int
    position_enu: tuple[float, float, float]
    velocity_enu: tuple[float, float, float]


def local_position(msg: object) -> LocalPosition:
    """LOCAL_POSITION_NED converted to ENU (so it compares directly with the VPS pose)."""
    m = msg
    p = ned_to_enu((m.x, m.y, m.z))
    v = ned_to_enu((m.vx, m.vy, m.vz))
    return LocalPosition(m.time_boot_ms, (float(p[0]), float(p[1]), float(p[2])),
                         (float(v[0]), float(v[1]), float(v[2])))


@dataclass(frozen=True)
class StatusText:
    severity: int
    severity_name: str
    text: str


def severity_name(severity: int) -> str:
    return _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_") or str(severity)


_CHUNK_LEN = 50


class StatusTextAssembler:
    """Joins MAVLink 2 multi-chunk STATUSTEXT (same non-zero ``id``) into one text.

    A chunk shorter than 50 characters ends its text; an unfinished text is emitted
    as it is when a newer id starts or after ``timeout_s``.
    """

    def __init__(self, timeout_s: float = 2.0) -> None:
        self.timeout_s = timeout_s
        self._parts: dict[int, tuple[float, int, list[str]]] = {}

    def feed(self, msg: object, now_s: float) -> list[StatusText]:
        text = _text(msg.text)
        sev = int(msg.severity)
        msg_id = int(getattr(msg, "id", 0))
        out = self.expire(now_s)
        if msg_id == 0:
            out.append(StatusText(sev, severity_name(sev), text))
            return out
        t0, sev0, parts = self._parts.get(msg_id, (now_s, sev, []))
        parts.append(text)
        if len(text) < _CHUNK_LEN:
            self._parts.pop(msg_id, None)
            out.append(StatusText(sev0, severity_name(sev0), "".join(parts)))
        else:
            self._parts[msg_id] = (t0, sev0, parts)
        return out

    def expire(self, now_s: float) -> list[StatusText]:
        out = []
        for msg_id, (t0, sev, parts) in list(self._parts.items()):
            if now_s - t0 > self.timeout_s:
                del self._parts[msg_id]
                out.append(StatusText(sev, severity_name(sev), "".join(parts)))
        return out


def _text(raw: object) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("utf-8", errors="replace")
    return str(raw).split("\x00", 1)[0]
