"""vps_node's parameters through its set_parameters service, as `ros2 param set` calls it: a read-only
one is refused with a reason, a live one takes effect on the published topics, a bad value is refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.testing import node_process, ros_context, set_parameters, wait_for
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_interfaces.msg import VpsStatus
from rpa_sim.render import SimCamera

pytestmark = pytest.mark.ros

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(640, 360, 70.0)


def test_read_only_refused_live_publish_vehicle_applied_bad_values_refused():
    truth = Pose(np.eye(3), np.array([0.0, 0.0, 0.6]) - BOARD.center)
    gray = cv2.cvtColor(SimCamera(CAMERA, BOARD, supersampling=1).frame_at_pose(truth).image, cv2.COLOR_BGR2GRAY)
    info = CameraInfo()
    CAMERA.fill_msg(info)
    got: dict[str, list] = {"target": [], "vehicle": [], "status": []}
    with node_process("rpa_vps", "vps_node") as proc, ros_context("vps_params") as node:
        for key, typ, topic in (("target", PoseStamped, "vps/target/pose"),
                                ("vehicle", PoseStamped, "vps/vehicle/pose"), ("status", VpsStatus, "vps/status")):
            node.create_subscription(typ, topic, lambda m, k=key: got[k].append(m), RELIABLE_QOS)
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        sec = [100]

        def send_until(predicate) -> bool:
            for _ in range(200):
                sec[0] += 1
                info_pub.publish(info)
                img_pub.publish(to_msg(gray, "mono8", stamp=Time(sec=sec[0]), frame_id="cam"))
                if wait_for(predicate, 0.15):
                    return True
            return False

        assert send_until(lambda: len(got["vehicle"]) >= 2 and len(got["target"]) >= 2), proc.output_lines[-20:]

        (r,) = set_parameters(node, "/vps_node", {"board_inner_cols": 9})
        assert not r.successful and "read-only" in r.reason and "board_inner_cols" in r.reason
        (r,) = set_parameters(node, "/vps_node", {"health_no_pose_warn_s": 0.0})
        assert not r.successful and "out of range" in r.reason
        (r,) = set_parameters(node, "/vps_node", {"publish_vehicle": "no"})
        assert not r.successful  # a string for a bool: refused by type

        (r,) = set_parameters(node, "/vps_node", {"publish_vehicle": False})
        assert r.successful, r.reason
        n_target = len(got["target"])
        assert send_until(lambda: len(got["target"]) >= n_target + 1)  # a frame that may have begun before
        n_vehicle, n_target = len(got["vehicle"]), len(got["target"])
        assert send_until(lambda: len(got["target"]) >= n_target + 5)
        assert len(got["vehicle"]) == n_vehicle  # the vehicle pose is off, the target pose still on

        (r,) = set_parameters(node, "/vps_node", {"publish_vehicle": True})
        assert r.successful, r.reason
        assert send_until(lambda: len(got["vehicle"]) >= n_vehicle + 3)
        assert proc.poll() is None
