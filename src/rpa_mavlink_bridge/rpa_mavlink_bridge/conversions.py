"""ROS messages <-> the bridge's plain values: the only module that knows ROS message types."""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rpa_common.stamps import sec_nanosec, stamp_ns
from sensor_msgs.msg import Imu

from rpa_interfaces.msg import AutopilotEkfStatus, AutopilotLocalPosition, AutopilotState, AutopilotStatusText
from rpa_mavlink_bridge.attitude import ImuSample
from rpa_mavlink_bridge.bridge import PoseSample
from rpa_mavlink_bridge.messages import EkfStatus, HeartbeatInfo, LocalPosition, StatusText


def pose_sample(msg: PoseStamped | PoseWithCovarianceStamped) -> PoseSample:
    """A PoseStamped (no covariance) or PoseWithCovarianceStamped as a :class:`PoseSample`."""
    if isinstance(msg, PoseWithCovarianceStamped):
        pose, cov = msg.pose.pose, tuple(float(c) for c in msg.pose.covariance)
    else:
        pose, cov = msg.pose, None
    p, q = pose.position, pose.orientation
    return PoseSample(stamp_ns(msg.header.stamp), msg.header.frame_id, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), cov)


def autopilot_state(header: object, link_state: str, connected: bool, url: str,
                    hb: HeartbeatInfo | None, heartbeat_age_s: float) -> AutopilotState:
    m = AutopilotState(header=header, link_state=link_state, connected=connected, url=url,
                       heartbeat_age_s=float(heartbeat_age_s) if math.isfinite(heartbeat_age_s) else math.nan)
    if hb is not None:
        m.system_id, m.component_id = hb.system_id, hb.component_id
        m.vehicle_type, m.autopilot_type = hb.vehicle_type, hb.autopilot_type
        m.mode, m.custom_mode, m.armed = hb.mode, hb.custom_mode, hb.armed
        m.system_status, m.system_status_name = hb.system_status, hb.system_status_name
    return m


def ekf_status(header: object, s: EkfStatus) -> AutopilotEkfStatus:
    return AutopilotEkfStatus(
        header=header, flags=s.flags, flags_set=list(s.flags_set), velocity_variance=s.velocity_variance,
        pos_horiz_variance=s.pos_horiz_variance, pos_vert_variance=s.pos_vert_variance,
        compass_variance=s.compass_variance, terrain_alt_variance=s.terrain_alt_variance,
        airspeed_variance=s.airspeed_variance)


def local_position(header: object, lp: LocalPosition) -> AutopilotLocalPosition:
    m = AutopilotLocalPosition(header=header, time_boot_ms=lp.time_boot_ms)
    m.position_m.x, m.position_m.y, m.position_m.z = lp.position_enu
    m.velocity_mps.x, m.velocity_mps.y, m.velocity_mps.z = lp.velocity_enu
    return m


def status_text(header: object, st: StatusText) -> AutopilotStatusText:
    return AutopilotStatusText(header=header, severity=st.severity, severity_name=st.severity_name, text=st.text)


def imu(frame_id: str, s: ImuSample, covariances: tuple[list[float], list[float], list[float]]) -> Imu:
    """sensor_msgs/Imu of an autopilot attitude (orientation and rates; no linear acceleration)."""
    m = Imu()
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = sec_nanosec(s.stamp_ns)
    o = m.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in s.orientation_xyzw)
    w = m.angular_velocity
    w.x, w.y, w.z = (float(c) for c in s.angular_velocity_flu)
    m.orientation_covariance, m.angular_velocity_covariance, m.linear_acceleration_covariance = (
        [float(c) for c in cov] for cov in covariances)
    return m
