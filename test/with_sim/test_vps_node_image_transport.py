"""vps_node's image input, serialized (image_transport_raw) or as rclpy's Image (the default): both give
the same pose of a rendered board; serialized bytes that are not an Image are counted and the node goes on."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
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
BOARD = ChessboardTarget(7, 5, 0.028)
R = cv2.Rodrigues(np.array([0.25, -0.15, 0.05]))[0]
TRUTH = Pose(R, np.array([0.02, -0.01, 0.7]) - R @ BOARD.center)  # the board in the camera frame


@pytest.mark.parametrize("raw", [True, False])
def test_pose_from_either_input_and_bad_bytes_counted(raw: bool) -> None:
    bgr = SimCamera(CAMERA, BOARD, supersampling=1).frame_at_pose(TRUTH).image
    params = {"board_inner_cols": 7, "board_inner_rows": 5, "board_square_size_m": 0.028,
              "image_transport_raw": raw}
    with node_process("rpa_vps", "vps_node", params=params) as proc, ros_context("vps_transport") as node:
        counters = watch_diagnostics(node, "vps_node: vps")
        statuses: list[VpsStatus] = []
        poses: list[PoseStamped] = []
        for topic, kind, sink in (("vps/status", VpsStatus, statuses), ("vps/target/pose", PoseStamped, poses)):
            node.create_subscription(kind, topic, sink.append, RELIABLE_QOS)
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        info = CameraInfo()
        CAMERA.fill_msg(info)
        sec = [100]

        def send(image: bool = True) -> None:
            sec[0] += 1
            info_pub.publish(info)
            msg = to_msg(bgr, "bgr8", stamp=Time(sec=sec[0]), frame_id="cam_frame")
            img_pub.publish(msg if image else serialize_message(msg)[:-7])  # bytes cut short: not an Image

        if raw:
            assert wait_for(lambda: (send(image=False), int(counters.get("bad_image", "0")) > 0)[1], 20.0,
                            interval_s=0.1), (counters, proc.output_lines[-5:])
            assert not statuses  # no header could be read: nothing to stamp a status with
        assert wait_for(lambda: (send(), bool(poses))[1], 30.0, interval_s=0.1), (counters, proc.output_lines[-5:])
        p = poses[-1]
        assert p.header.frame_id == "cam_frame" and p.header.stamp.sec > 100 and p.header.stamp.nanosec == 0
        got = np.array([p.pose.position.x, p.pose.position.y, p.pose.position.z])
        assert np.linalg.norm(got - TRUTH.t) < 0.005, (got, TRUTH.t)
        assert proc.poll() is None
