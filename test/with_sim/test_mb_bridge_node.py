"""bridge_node in a real ROS graph, feeding a real pymavlink peer that plays the autopilot."""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.qos import RELIABLE_QOS
from rpa_common.testing import DiagnosticsWatch, node_process, ros_context, wait_for

from rpa_interfaces.msg import (
    AutopilotEkfStatus,
    AutopilotLocalPosition,
    AutopilotState,
    AutopilotStatusText,
    VpsStatus,
)
from rpa_sim.autopilot.peer import AutopilotPeer
from rpa_sim.autopilot.testing import pose_message, vpe_with, vps_status_message

pytestmark = pytest.mark.ros
S = 1_000_000_000


class Graph(DiagnosticsWatch):
    """Publishers for the bridge's inputs and recorders of its outputs and diagnostics, in one test node."""

    def __init__(self, node, pose_type=PoseWithCovarianceStamped, topic="vps/vehicle/pose_cov"):
        super().__init__(node, "mavlink_bridge")
        self.node = node
        self.pose_pub = node.create_publisher(pose_type, topic, RELIABLE_QOS)
        self.status_pub = node.create_publisher(VpsStatus, "vps/status", RELIABLE_QOS)
        self.got: dict[str, list] = {k: [] for k in ("state", "ekf", "local", "text")}
        for key, typ, name in (("state", AutopilotState, "autopilot/state"),
                               ("ekf", AutopilotEkfStatus, "autopilot/ekf_status"),
                               ("local", AutopilotLocalPosition, "autopilot/local_position"),
                               ("text", AutopilotStatusText, "autopilot/statustext")):
            node.create_subscription(typ, name, self.got[key].append, RELIABLE_QOS)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def ready(self, proc, mode: str = "LOITER") -> AutopilotState:
        """Wait (with a deadline) until the bridge listens and has published the connected state we need."""
        assert wait_for(lambda: self.pose_pub.get_subscription_count() > 0, 15), "\n".join(proc.output_lines)
        assert wait_for(lambda: self.status_pub.get_subscription_count() > 0, 15), "\n".join(proc.output_lines)
        assert wait_for(lambda: self.state_where(connected=True, mode=mode), 10), "\n".join(proc.output_lines)
        return self.state_where(connected=True, mode=mode)

    def state_where(self, since: int = 0, **fields) -> AutopilotState | None:
        """The first AutopilotState (from index ``since``) whose fields have these values, else None."""
        for st in self.got["state"][since:]:
            if all(getattr(st, k) == v for k, v in fields.items()):
                return st
        return None

    def text_where(self, text: str):
        return next((t for t in self.got["text"] if t.text == text), None)

    def pose(self, stamp_ns: int, position=(1.0, 2.0, 3.0), q=(0.0, 0.0, 0.0, 1.0), cov=None, frame="map"):
        self.pose_pub.publish(pose_message(self.pose_pub.msg_type, stamp_ns, position, q, cov, frame))

    def status(self, stamp_ns: int, reset_counter: int) -> None:
        self.status_pub.publish(vps_status_message(stamp_ns, reset_counter))


def test_pose_cov_to_vision_position_estimate_end_to_end():
    with AutopilotPeer() as peer, node_process("rpa_mavlink_bridge", "bridge_node", params={
            "url": f"udpout:127.0.0.1:{peer.port}"}) as proc, ros_context("mb_test") as node:
        g = Graph(node)
        state = g.ready(proc)
        assert (state.mode, state.armed, state.system_id, state.link_state) == ("LOITER", False, 1, "connected")
        assert all(s.mode == "LOITER" and s.system_id == 1 for s in g.got["state"] if s.connected)
        # the bridge asks for the telemetry it republishes (MAV_CMD_SET_MESSAGE_INTERVAL)
        requests = peer.wait_for("COMMAND_LONG", count=3, where=lambda c: c.command == 511)
        assert {int(c.param1) for c in requests} == {mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                                     mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                                                     mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION}

        # ENU (1, 2, 3), nose east, with a covariance; status says reset counter 7
        cov = np.diag([1.0, 4.0, 9.0, 0.01, 0.02, 0.03])
        cov[0, 2] = cov[2, 0] = 0.5
        s1 = g.now_ns()
        g.status(s1, 7)  # the frame's status, then its pose (vps_node's order): paired by stamp
        g.pose(s1, cov=cov)
        m = vpe_with(peer, s1 // 1000)
        assert (m.x, m.y, m.z) == (2.0, 1.0, -3.0)
        assert math.degrees(m.yaw) == pytest.approx(90.0, abs=1e-4)
        assert (m.roll, m.pitch) == pytest.approx((0.0, 0.0), abs=1e-6)
        c = list(m.covariance)
        assert [c[i] for i in (0, 6, 11, 15, 18, 20)] == pytest.approx([4.0, 1.0, 9.0, 0.01, 0.02, 0.03])
        assert c[7] == pytest.approx(-0.5)  # east-up becomes east-down
        assert m.reset_counter == 7
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 197)

        # the VPS resets: the counter follows
        assert wait_for(lambda: g.now_ns() > s1 + S // 20, 2)  # the next frame, under the 30 Hz cap
        s2 = g.now_ns()
        g.pose(s2, cov=cov)  # this time the pose arrives first: it waits for its status
        g.status(s2, 8)
        assert vpe_with(peer, s2 // 1000).reset_counter == 8

        # NaN, inf and stale poses are dropped and counted, never sent
        g.pose(g.now_ns(), position=(math.nan, 0.0, 0.0), cov=cov)
        g.pose(g.now_ns(), q=(0.0, 0.0, math.inf, 1.0), cov=cov)
        g.pose(g.now_ns() - S, cov=cov)
        assert wait_for(lambda: g.counter("dropped_not_finite") == 2 and g.counter("dropped_stale") == 1, 4)
        s3 = g.now_ns()
        g.pose(s3, cov=cov)
        vpe_with(peer, s3 // 1000)
        usecs = [v.usec for v in peer.messages("VISION_POSITION_ESTIMATE")]
        assert usecs == [s1 // 1000, s2 // 1000, s3 // 1000]

        # ~100 Hz for about a second: the 30 Hz cap holds over whatever time the poses arrived in
        peer.clear()
        assert wait_for(lambda: g.counter("received") == 6, 4)
        t0 = time.monotonic()
        for _ in range(100):
            g.pose(g.now_ns(), cov=cov)
            time.sleep(0.01)  # paces the input (100 Hz); not a wait
        assert wait_for(lambda: g.counter("received") == 106, 5), g.values
        window_s = time.monotonic() - t0  # every pose was decided within this window
        n = len(peer.messages("VISION_POSITION_ESTIMATE"))
        assert 5 <= n <= 1.5 + 30.0 * window_s, (n, window_s)
        assert wait_for(lambda: g.counter("dropped_rate_cap") >= 100 - n, 4)

        # what the autopilot reports comes back on ROS topics
        peer.send(mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_WARNING, b"EKF3 IMU0 is using ExtNav"))
        peer.send(mavlink2.MAVLink_ekf_status_report_message(mavlink2.EKF_ATTITUDE | mavlink2.EKF_POS_HORIZ_REL,
                                                             0.1, 0.2, 0.3, 0.4, 0.5))
        peer.send(mavlink2.MAVLink_local_position_ned_message(5000, 2.0, 1.0, -3.0, 0.5, -1.0, 0.2))
        assert wait_for(lambda: g.text_where("EKF3 IMU0 is using ExtNav") and g.got["ekf"] and g.got["local"], 5)
        assert g.text_where("EKF3 IMU0 is using ExtNav").severity_name == "WARNING"
        assert list(g.got["ekf"][0].flags_set) == ["EKF_ATTITUDE", "EKF_POS_HORIZ_REL"]
        lp = g.got["local"][0]
        assert (lp.position_m.x, lp.position_m.y, lp.position_m.z) == (1.0, 2.0, 3.0)  # back in ENU
        assert lp.header.frame_id == "map"
        assert g.values.get("link_state") == "connected"
        assert g.values.get("reset_counter_source") == "vps/status"


def test_pose_input_configured_noise_origin_and_link_loss():
    peer = AutopilotPeer(heartbeat_rate_hz=5.0).start()
    params = {"url": f"udpout:127.0.0.1:{peer.port}", "input_type": "pose", "position_noise_m": 0.1,
              "set_origin": True, "origin_latitude_deg": 47.3977419, "origin_longitude_deg": 8.5455938,
              "origin_altitude_m": 488.25, "origin_retry_period_s": 0.3, "origin_max_attempts": 1000,
              "autopilot_timeout_s": 0.8,
              "heartbeat_rate_hz": 5.0}
    try:
        with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as proc, ros_context("mb_test2") as node:
            g = Graph(node, PoseStamped, "vps/vehicle/pose")
            g.ready(proc)
            origins = peer.wait_for("SET_GPS_GLOBAL_ORIGIN", count=2, timeout_s=5)  # repeated while unconfirmed
            assert len(origins) >= 2
            o = origins[0]
            assert (o.target_system, o.latitude, o.longitude, o.altitude) == (1, 473977419, 85455938, 488250)
            homes = peer.messages("SET_HOME_POSITION")
            assert homes and (homes[0].latitude, homes[0].longitude, homes[0].altitude) == (473977419, 85455938,
                                                                                             488250)
            peer.confirm_origin = True       # the autopilot answers GPS_GLOBAL_ORIGIN: no more repeats
            assert wait_for(lambda: g.values.get("origin") == "confirmed", 5)
            n = len(peer.messages("SET_GPS_GLOBAL_ORIGIN"))
            hb = len(peer.messages("HEARTBEAT"))  # five more of the bridge's 5 Hz heartbeats: 3 retry periods
            assert len(peer.wait_for("HEARTBEAT", count=hb + 5, timeout_s=5)) >= hb + 5
            assert len(peer.messages("SET_GPS_GLOBAL_ORIGIN")) == n

            # PoseStamped has no covariance: the configured noise goes out, never zeros
            s1 = g.now_ns()
            g.pose(s1)
            c = list(vpe_with(peer, s1 // 1000).covariance)
            assert [c[i] for i in (0, 6, 11)] == pytest.approx([0.01, 0.01, 0.01])
            assert all(c[i] > 0 for i in (15, 18, 20))
            assert wait_for(lambda: g.values.get("reset_counter_source", "").startswith("none"), 4)

            # the autopilot goes silent: state "lost", poses held back and counted, then it comes back
            peer.heartbeats_enabled = False
            assert wait_for(lambda: g.state_where(link_state="lost", connected=False), 5)
            n = len(g.got["state"])
            g.pose(g.now_ns())
            assert wait_for(lambda: g.counter("dropped_link_down") >= 1, 4)
            peer.heartbeats_enabled = True
            assert wait_for(lambda: g.state_where(since=n, connected=True, mode="LOITER"), 5)
            s2 = g.now_ns()
            g.pose(s2)
            vpe_with(peer, s2 // 1000)
            assert wait_for(lambda: g.counter("link_autopilot_losses") >= 1, 3)
    finally:
        peer.stop()


def test_signed_node_talks_to_a_signed_autopilot(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text("rpa vision test passphrase\n")
    key_file.chmod(0o600)  # a key others may read is refused
    key = hashlib.sha256(b"rpa vision test passphrase").digest()
    with AutopilotPeer(signing_key=key) as peer, node_process("rpa_mavlink_bridge", "bridge_node", params={
            "url": f"udpout:127.0.0.1:{peer.port}", "signing_key_file": str(key_file)}) as proc, \
            ros_context("mb_test3") as node:
        g = Graph(node)
        g.ready(proc)
        s1 = g.now_ns()
        g.pose(s1)
        m = vpe_with(peer, s1 // 1000)
        assert m.get_signed()
        assert peer.conn.mav.signing.badsig_count == 0


@pytest.mark.parametrize(("params", "message"), [
    ({"url": "bogus"}, "link URL 'bogus'"),
    ({"signing_key_file": "/nonexistent/key"}, "signing key file"),
    ({"input_type": "odometry"}, "input_type"),
    ({"rate_cap_hz": 500.0}, "rate_cap_hz"),
])
def test_bad_parameters_end_in_one_line_and_exit_2(params, message):
    with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as proc:
        assert proc.wait(30) == 2
        assert wait_for(lambda: any("error" in line for line in proc.output_lines), 5), proc.output_lines
    errors = [line for line in proc.output_lines if "error" in line]
    assert len(errors) == 1 and message in errors[0], proc.output_lines
    assert not any("Traceback" in line for line in proc.output_lines)


def test_shipped_params_file_loads_and_matches_the_declared_parameters():
    import yaml

    from rpa_mavlink_bridge.bridge_node import PARAMETERS

    path = Path(__file__).resolve().parents[2] / "src" / "rpa_mavlink_bridge" / "config" / "bridge_node.yaml"
    values = yaml.safe_load(path.read_text())["/**/mavlink_bridge"]["ros__parameters"]
    assert set(values) <= {p.name for p in PARAMETERS}
    for k, v in values.items():
        PARAMETERS.check(k, v)  # its type (rclpy refuses another), range and choices
    # and the node starts from it (the serial port swapped for a peer)
    with AutopilotPeer() as peer, node_process("rpa_mavlink_bridge", "bridge_node",
                                               args=["--ros-args", "--params-file", str(path)],
                                               params={"url": f"udpout:127.0.0.1:{peer.port}"}) as proc:
        assert peer.wait_for("HEARTBEAT", timeout_s=15), proc.output_lines
        assert proc.poll() is None
