"""Issue 9, vps_node: an image before any camera_info gets a vps/status saying why, and health
follows what happened to recent frames (WARN when every frame is refused, not "target tracked").
A gated pose is counted under its rejection's name (issue 14: the names come from the enum)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.testing import node_process, ros_context, wait_for, watch_diagnostics
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_interfaces.msg import VpsStatus
from rpa_sim.render import SimCamera

pytestmark = pytest.mark.ros

CAMERA = CameraModel.from_fov(640, 360, 70.0)


def test_status_before_camera_info_and_warn_while_every_frame_is_refused():
    with node_process("rpa_vps", "vps_node", params={"health_no_pose_warn_s": 1.0}) as proc, \
            ros_context("vps_faults") as node:
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        statuses: list[VpsStatus] = []
        diags: list[DiagnosticStatus] = []
        node.create_subscription(VpsStatus, "vps/status", statuses.append, RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: diags.extend(s for s in m.status if s.name == "vps_node: vps"),
                                 RELIABLE_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        sec = [100]

        def send(shape=(360, 640)):
            sec[0] += 1
            img_pub.publish(to_msg(np.full(shape, 90, np.uint8), "mono8", stamp=Time(sec=sec[0]), frame_id="cam"))

        # an image before any camera_info: a status that says why, with the image's stamp
        assert wait_for(lambda: (send(), any(s.rejected_reason == "no_camera_info" for s in statuses))[1], 15.0)
        st = next(s for s in statuses if s.rejected_reason == "no_camera_info")
        assert not st.detected and st.header.stamp.sec > 100 and st.header.frame_id == "cam"

        # a camera_info, then only frames that are refused (wrong size): health must not say OK
        m = CameraInfo()
        CAMERA.fill_msg(m)
        info_pub.publish(m)
        n0 = len(statuses)

        def refused_and_warned():
            info_pub.publish(m)
            send((200, 300))
            last = diags[-1] if diags else None
            return (any(s.rejected_reason == "size_mismatch" for s in statuses[n0:]) and last is not None
                    and last.level == DiagnosticStatus.WARN and "no pose" in last.message)
        assert wait_for(refused_and_warned, 20.0), [d.message for d in diags[-3:]]
        assert not any(d.level == DiagnosticStatus.OK for d in diags)


def test_a_gated_pose_is_counted_under_its_rejection_and_said_in_the_status():
    """Every pose fails a 0.01 px reprojection gate: each status says ``reprojection_error`` and
    /diagnostics counts ``rejected_reprojection_error`` (the names the analysis and people read)."""
    board = ChessboardTarget(7, 5, 0.028)
    R = cv2.Rodrigues(np.array([0.25, -0.15, 0.05]))[0]
    gray = cv2.cvtColor(SimCamera(CAMERA, board, supersampling=1).frame_at_pose(
        Pose(R, np.array([0.02, -0.01, 0.7]) - R @ board.center)).image, cv2.COLOR_BGR2GRAY)
    with node_process("rpa_vps", "vps_node", params={"gate_max_reprojection_px": 0.01}) as proc, \
            ros_context("vps_gated") as node:
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        statuses: list[VpsStatus] = []
        node.create_subscription(VpsStatus, "vps/status", statuses.append, RELIABLE_QOS)
        counters = watch_diagnostics(node, "vps_node: vps")
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        info = CameraInfo()
        CAMERA.fill_msg(info)
        sec = [100]

        def send_and_check() -> bool:
            sec[0] += 1
            info_pub.publish(info)
            img_pub.publish(to_msg(gray, "mono8", stamp=Time(sec=sec[0]), frame_id="cam"))
            return (any(s.rejected_reason == "reprojection_error" for s in statuses)
                    and int(counters.get("rejected_reprojection_error", "0")) > 0)
        assert wait_for(send_and_check, 30.0, interval_s=0.1), (counters, [s.rejected_reason for s in statuses[-3:]])
        assert not any(s.detected for s in statuses)
        assert {s.track_state for s in statuses} == {"lost"}
        assert all(s.detector_path in ("roi", "guided", "downscaled") for s in statuses if s.rejected_reason)
        rejection_counters = {k.split(" ")[0] for k in counters if k.startswith("rejected_")}  # "<name> rate (1/s)" too
        assert rejection_counters == {"rejected_reprojection_error"}, list(counters)
