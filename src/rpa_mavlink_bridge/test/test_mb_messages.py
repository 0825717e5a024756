"""pymavlink message builders and decoders, checked by packing and decoding with pymavlink."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from rpa_mavlink_bridge import messages
from rpa_mavlink_bridge.bridge import Origin, VisionPosition, VisionSpeed


def wire(msg: object) -> object:
    """Pack with one pymavlink endpoint and decode with another."""
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=197)
    rx = mavlink2.MAVLink(None)
    out = rx.parse_buffer(msg.pack(tx))
    assert out and len(out) == 1 and out[0].get_type() != "BAD_DATA"
    return out[0]


def test_vision_position_estimate_fields_survive_the_wire():
    cov = tuple(float(i) for i in range(21))
    m = wire(messages.vision_position_estimate(VisionPosition(123456789, 2.0, 1.0, -3.0, 0.1, -0.2, 1.5, cov, 9)))
    assert (m.usec, m.x, m.y, m.z, m.reset_counter) == (123456789, 2.0, 1.0, -3.0, 9)
    assert (m.roll, m.pitch, m.yaw) == pytest.approx((0.1, -0.2, 1.5))
    assert list(m.covariance) == list(cov)


def test_vision_position_estimate_carries_nan_for_unknown():
    cov = (math.nan,) + (0.0,) * 20
    m = wire(messages.vision_position_estimate(VisionPosition(1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, cov, 0)))
    assert math.isnan(m.covariance[0])


def test_vision_speed_estimate():
    m = wire(messages.vision_speed_estimate(VisionSpeed(5, 1.0, -2.0, 0.5, tuple(float(i) for i in range(9)), 3)))
    assert (m.usec, m.x, m.y, m.z, m.reset_counter) == (5, 1.0, -2.0, 0.5, 3)
    assert list(m.covariance) == [float(i) for i in range(9)]


def test_origin_and_home_in_mavlink_units():
    o = Origin(47.3977419, 8.5455938, 488.25)
    g = wire(messages.set_gps_global_origin(1, o, 42))
    assert (g.target_system, g.latitude, g.longitude, g.altitude, g.time_usec) == (1, 473977419, 85455938, 488250, 42)
    h = wire(messages.set_home_position(1, o, 42))
    assert (h.latitude, h.longitude, h.altitude) == (473977419, 85455938, 488250)
    assert (h.x, h.y, h.z) == (0.0, 0.0, 0.0) and list(h.q) == [1.0, 0.0, 0.0, 0.0]


def test_set_message_interval_request():
    c = wire(messages.set_message_interval(1, 1, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 4.0))
    assert c.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL == 511
    assert (c.param1, c.param2) == (32.0, 250000.0)


@pytest.mark.parametrize(("custom_mode", "name"), [(0, "STABILIZE"), (2, "ALT_HOLD"), (4, "GUIDED"),
                                                   (5, "LOITER"), (20, "GUIDED_NOGPS"), (99, "Mode(99)")])
def test_copter_mode_names(custom_mode, name):
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert messages.mode_name(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                              custom_mode) == name


def test_mode_names_need_ardupilot_and_the_custom_mode_flag():
    assert messages.mode_name(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
                              mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5) == "Mode(5)"
    assert messages.mode_name(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 5) == "Mode(5)"
    assert messages.mode_name(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                              mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5) == "FLY_BY_WIRE_A"


def test_heartbeat_info_armed_and_status():
    hb = wire(mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 20,
        mavlink2.MAV_STATE_ACTIVE, 3))
    info = messages.heartbeat_info(hb)
    assert (info.mode, info.armed, info.system_status_name) == ("GUIDED_NOGPS", True, "ACTIVE")
    assert (info.system_id, info.component_id) == (1, 197)


def test_ekf_flag_names():
    flags = mavlink2.EKF_ATTITUDE | mavlink2.EKF_POS_HORIZ_REL | mavlink2.EKF_UNINITIALIZED
    s = messages.ekf_status(wire(mavlink2.MAVLink_ekf_status_report_message(flags, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)))
    assert s.flags == flags
    assert s.flags_set == ("EKF_ATTITUDE", "EKF_POS_HORIZ_REL", "EKF_UNINITIALIZED")
    assert (s.velocity_variance, s.airspeed_variance) == pytest.approx((0.1, 0.6))


def test_local_position_ned_is_reported_in_enu():
    ned = mavlink2.MAVLink_local_position_ned_message(1000, 2.0, 1.0, -3.0, 0.5, -1.0, 0.2)
    lp = messages.local_position(wire(ned))
    assert lp.position_enu == (1.0, 2.0, 3.0)
    assert lp.velocity_enu == pytest.approx((-1.0, 0.5, -0.2))
    assert lp.time_boot_ms == 1000


def statustext(text: bytes, msg_id: int = 0, chunk: int = 0, severity: int = mavlink2.MAV_SEVERITY_WARNING) -> object:
    return wire(mavlink2.MAVLink_statustext_message(severity, text, msg_id, chunk))


def test_statustext_single_and_chunked():
    a = messages.StatusTextAssembler()
    out = a.feed(statustext(b"PreArm: VisOdom: not healthy"), 0.0)
    assert [(s.severity_name, s.text) for s in out] == [("WARNING", "PreArm: VisOdom: not healthy")]
    first = b"x" * 50
    assert a.feed(statustext(first, msg_id=3, chunk=0), 1.0) == []
    out = a.feed(statustext(b"tail", msg_id=3, chunk=1), 1.1)
    assert [s.text for s in out] == ["x" * 50 + "tail"]


def test_statustext_unfinished_chunks_expire():
    a = messages.StatusTextAssembler(timeout_s=1.0)
    assert a.feed(statustext(b"y" * 50, msg_id=4), 0.0) == []
    assert [s.text for s in a.expire(2.0)] == ["y" * 50]
    assert a.expire(3.0) == []
