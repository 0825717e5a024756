"""bridge_node's autopilot attitude (autopilot/imu through TIMESYNC) and LANDING_TARGET, end to end
against a real pymavlink peer."""

from __future__ import annotations

import itertools
import math
import statistics
import time

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.qos import RELIABLE_QOS
from rpa_common.stamps import sec_nanosec, stamp_ns
from rpa_common.testing import DiagnosticsWatch, node_process, ros_context, wait_for
from sensor_msgs.msg import Imu

from rpa_sim.autopilot.peer import AutopilotPeer

pytestmark = pytest.mark.ros
YAW_RATE = 0.2  # rad/s: the peer's yaw encodes its sample time
ROLL, PITCH = math.radians(5.0), math.radians(-3.0)


def _peer_attitude(t0_ns):
    def truth(t_ns):
        yaw = YAW_RATE * (t_ns - t0_ns) / 1e9
        cr, sr, cp, sp, cy, sy = (math.cos(ROLL / 2), math.sin(ROLL / 2), math.cos(PITCH / 2),
                                  math.sin(PITCH / 2), math.cos(yaw / 2), math.sin(yaw / 2))
        q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
             cr * cp * sy - sr * sp * cy)  # Z-Y-X Euler -> (w, x, y, z), the textbook formula
        return q, (0.01, 0.02, YAW_RATE)
    return truth


def _enu_yaw(m: Imu) -> float:
    o = m.orientation
    return math.atan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z))


def test_attitude_reaches_autopilot_imu_stamped_by_timesync_not_by_arrival():
    latency = 0.03
    t0 = time.time_ns()
    with AutopilotPeer(attitude=_peer_attitude(t0), attitude_latency_s=latency) as peer, \
            node_process("rpa_mavlink_bridge", "bridge_node", params={
                "url": f"udpout:127.0.0.1:{peer.port}", "timesync_period_s": 0.2, "attitude_stddev_deg": 0.7,
                "gyro_stddev_dps": 1.5}) as proc, ros_context("mb_att") as node:
        got: list[Imu] = []
        node.create_subscription(Imu, "autopilot/imu", got.append, RELIABLE_QOS)
        diag = DiagnosticsWatch(node, "mavlink_bridge")
        # the bridge asks for ATTITUDE_QUATERNION at 50 Hz and for the autopilot's time
        assert peer.wait_for("COMMAND_LONG", timeout_s=15, where=lambda m: int(m.param1) ==
                             mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION and m.param2 == pytest.approx(20000)), \
            "\n".join(proc.output_lines)
        assert peer.wait_for("TIMESYNC", count=3, timeout_s=10)
        assert wait_for(lambda: diag.values.get("attitude_stamp_source") == "timesync", 10), diag.values
        n0 = len(got)
        assert wait_for(lambda: len(got) >= n0 + 100, 15), len(got)
        msgs = got[n0:]
        # the sample's true instant, from the yaw it carries (NED yaw = rate * t, ENU yaw = 90 deg - NED yaw)
        errors_ms = []
        for m in msgs:
            ned_yaw = math.pi / 2 - _enu_yaw(m)
            t_true = t0 + ned_yaw / YAW_RATE * 1e9
            errors_ms.append((stamp_ns(m.header.stamp) - t_true) / 1e6)
        med = statistics.median(errors_ms)
        print(f"\nattitude stamp error with TIMESYNC: median {med:.2f} ms, max |e| "
              f"{max(map(abs, errors_ms)):.2f} ms; the link latency {1000 * latency:.0f} ms")
        assert abs(med) < 5.0 and max(map(abs, errors_ms)) < 15.0, errors_ms[:10]
        m = msgs[-1]
        assert m.header.frame_id == "base_link"
        # roll as it is, pitch and the body rates' y, z negated (FRD -> FLU)
        o = m.orientation
        roll = math.atan2(2 * (o.w * o.x + o.y * o.z), 1 - 2 * (o.x * o.x + o.y * o.y))
        assert roll == pytest.approx(ROLL, abs=1e-5)
        w = m.angular_velocity
        assert (w.x, w.y, w.z) == pytest.approx((0.01, -0.02, -YAW_RATE), abs=1e-6)
        assert m.orientation_covariance[0] == pytest.approx(math.radians(0.7) ** 2)
        assert m.angular_velocity_covariance[8] == pytest.approx(math.radians(1.5) ** 2)
        assert m.linear_acceleration_covariance[0] == -1.0
        steps = [stamp_ns(b.header.stamp) - stamp_ns(a.header.stamp) for a, b in itertools.pairwise(msgs)]
        assert statistics.median(steps) == pytest.approx(20e6, abs=1e6)  # 50 Hz

        # the stream stops (as after an autopilot reboot): health goes red and the bridge asks again
        truth = peer.attitude
        peer.attitude = lambda _t: None
        assert wait_for(lambda: diag.level == DiagnosticStatus.ERROR and "attitude" in diag.message, 10), \
            (diag.level, diag.message)
        asked = len(peer.messages("COMMAND_LONG"))
        peer.forget_intervals()
        peer.attitude = truth
        assert wait_for(lambda: len(peer.messages("COMMAND_LONG")) > asked and peer.intervals_us.get(
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), 10)
        n1 = len(got)
        assert wait_for(lambda: len(got) > n1 + 20, 10)
        assert wait_for(lambda: diag.counter("attitude_rerequests") >= 1, 5), diag.values

        # a reboot: boot time restarts and the stream must be asked for again; the next TIMESYNC answer
        # disagrees with the estimate by far more than its round trip, which restarts it
        peer.reboot()
        assert wait_for(lambda: diag.counter("timesync_resets") >= 1, 10), diag.values
        n2 = len(got)
        assert wait_for(lambda: len(got) >= n2 + 50, 10)
        late = [(stamp_ns(m.header.stamp) - (t0 + (math.pi / 2 - _enu_yaw(m)) / YAW_RATE * 1e9)) / 1e6
                for m in got[n2 + 25:]]
        assert abs(statistics.median(late)) < 5.0, late[:10]


K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
AIM = (0.16, 0.10, 0.0)


def test_landing_target_end_to_end_against_opencv_projection_and_staleness():
    with AutopilotPeer() as peer, node_process("rpa_mavlink_bridge", "bridge_node", params={
            "url": f"udpout:127.0.0.1:{peer.port}", "landing_target": True, "landing_target_id": 7,
            "landing_target_aim_m": list(AIM), "landing_target_size_m": [0.44, 0.32],
            "landing_target_max_age_s": 0.2, "attitude_rate_hz": 0.0}) as proc, ros_context("mb_lt") as node:
        pub = node.create_publisher(PoseStamped, "vps/target/pose", RELIABLE_QOS)
        diag = DiagnosticsWatch(node, "mavlink_bridge")
        assert wait_for(lambda: pub.get_subscription_count() > 0, 15), "\n".join(proc.output_lines)
        assert peer.wait_for("HEARTBEAT", timeout_s=10)
        assert wait_for(lambda: diag.values.get("link_state") == "connected", 10)
        rvec, tvec = np.array([0.1, -0.2, 1.3]), np.array([0.25, -0.15, 1.8])
        R = cv2.Rodrigues(rvec)[0]
        w = math.sqrt(1 + np.trace(R)) / 2
        q = ((R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w)

        def send(stamp):
            m = PoseStamped()
            m.header.frame_id = "camera_optical_frame"
            m.header.stamp.sec, m.header.stamp.nanosec = sec_nanosec(stamp)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = tvec
            o = m.pose.orientation
            o.x, o.y, o.z, o.w = q
            pub.publish(m)

        stamp = node.get_clock().now().nanoseconds
        send(stamp)
        got = peer.wait_for("LANDING_TARGET", timeout_s=5)
        assert got, "\n".join(proc.output_lines[-20:])
        lt = got[0]
        (u, v), = cv2.projectPoints(np.array([AIM]), rvec, tvec, K, None)[0][:, 0]
        assert lt.angle_x == pytest.approx(math.atan((u - 640) / 900), abs=1e-6)
        assert lt.angle_y == pytest.approx(math.atan((v - 360) / 900), abs=1e-6)
        p = R @ np.array(AIM) + tvec
        assert lt.distance == pytest.approx(np.linalg.norm(p), rel=1e-6)
        assert (lt.x, lt.y, lt.z) == pytest.approx((-p[1], p[0], p[2]), abs=1e-5)  # body FRD, downward camera
        assert lt.size_x == pytest.approx(2 * math.atan(0.22 / lt.distance), rel=1e-5)
        assert (lt.target_num, lt.frame, lt.position_valid, lt.time_usec) == (
            7, mavlink2.MAV_FRAME_BODY_FRD, 1, stamp // 1000)
        assert lt.type == mavlink2.LANDING_TARGET_TYPE_VISION_FIDUCIAL
        # a pose older than landing_target_max_age_s is counted, never sent
        send(node.get_clock().now().nanoseconds - 500_000_000)
        assert wait_for(lambda: diag.counter("landing_target_dropped_stale") == 1, 5), diag.values
        assert len(peer.messages("LANDING_TARGET")) == 1
        # the autopilot's own TIMESYNC request (tc1 = 0) is answered with our time, its ts1 echoed
        peer.send(mavlink2.MAVLink_timesync_message(tc1=0, ts1=424242))
        ans = peer.wait_for("TIMESYNC", timeout_s=5, where=lambda m: m.ts1 == 424242 and m.tc1 != 0)
        assert ans and abs(ans[0].tc1 - time.time_ns()) < 2 * 10**9, [m.tc1 for m in ans]
