"""Issue 21 item 4: with landing_target_aim_m left at its default, LANDING_TARGET aims at the pad's centre, for
both target types: bridge_node learns it from the board -> target transform vps_node latches on /tf_static.

Before, the default [0, 0, 0] was the first inner corner: about 10 cm off on a small board."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rpa_common.qos import RELIABLE_QOS
from rpa_common.rotations import quaternion_from_matrix, so3_exp
from rpa_common.stamps import sec_nanosec
from rpa_common.testing import DiagnosticsWatch, node_process, ros_context, wait_for

from rpa_camera.target import target_from_params
from rpa_sim.autopilot.peer import AutopilotPeer

pytestmark = pytest.mark.ros

CHESSBOARD = {"target_type": "chessboard", "board_inner_cols": 7, "board_inner_rows": 5, "board_square_size_m": 0.028}


def _centre(params: dict) -> np.ndarray:
    """The pad's centre in the target frame, from the target's own geometry (the chessboard by hand)."""
    if params["target_type"] == "chessboard":
        s = params["board_square_size_m"]
        return np.array([(params["board_inner_cols"] - 1) * s / 2, (params["board_inner_rows"] - 1) * s / 2, 0.0])
    return np.asarray(target_from_params(params).center, dtype=float)


@pytest.mark.parametrize("pad", [CHESSBOARD, {"target_type": "charuco"}], ids=["chessboard", "charuco"])
def test_landing_target_aims_at_the_pads_centre_by_default(pad):
    centre = _centre(pad)
    assert np.linalg.norm(centre) > 0.05  # the old default, the target frame's origin, is far from it
    with AutopilotPeer() as peer, \
            node_process("rpa_vps", "vps_node", params={**pad, "attitude_aiding": False}) as vps, \
            node_process("rpa_mavlink_bridge", "bridge_node", params={
                "url": f"udpout:127.0.0.1:{peer.port}", "landing_target": True, "attitude_rate_hz": 0.0,
                "timesync_period_s": 0.0}) as bridge, ros_context("lt_aim") as node:
        pub = node.create_publisher(PoseStamped, "vps/target/pose", RELIABLE_QOS)
        diag = DiagnosticsWatch(node, "mavlink_bridge")
        assert wait_for(lambda: diag.values.get("link_state") == "connected", 15), "\n".join(bridge.output_lines)
        assert wait_for(lambda: any("aiming at the pad's centre" in ln for ln in bridge.output_lines), 15), \
            "\n".join(bridge.output_lines + vps.output_lines)
        R, t = so3_exp([0.15, -0.1, 0.4]), np.array([0.1, -0.05, 1.5])  # the target in the camera frame
        q = quaternion_from_matrix(R)

        def send() -> None:
            m = PoseStamped()
            m.header.frame_id = "camera_optical_frame"
            m.header.stamp.sec, m.header.stamp.nanosec = sec_nanosec(node.get_clock().now().nanoseconds)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in t)
            m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = \
                (float(v) for v in q)
            pub.publish(m)

        got = []
        for _ in range(20):  # the publisher may be matched late: send until one arrives
            send()
            got = peer.wait_for("LANDING_TARGET", timeout_s=0.5)
            if got:
                break
        assert got, "\n".join(bridge.output_lines[-20:])
        lt = got[0]
        p = R @ centre + t  # the pad's centre in the camera optical frame
        assert lt.angle_x == pytest.approx(math.atan2(p[0], p[2]), abs=1e-6)
        assert lt.angle_y == pytest.approx(math.atan2(p[1], p[2]), abs=1e-6)
        assert lt.distance == pytest.approx(float(np.linalg.norm(p)), rel=1e-6)
        assert (lt.x, lt.y, lt.z) == pytest.approx((-p[1], p[0], p[2]), abs=1e-5)  # body FRD, downward camera
