"""vps_node's TF output, read by a real rclpy peer: /tf_static (latched: a subscriber that joins late
still gets it), /tf (one transform per pose, the image's stamp) and ArduPilot's /ap/tf.

The expected transforms are composed here from the node's parameters with rpa_common.rotations,
not with the node's code: the extrinsics and the board placement from xyz + roll/pitch/yaw, the
target frame from the board's size. The vehicle transform must equal vps/vehicle/pose and be what
the static tree and vps/target/pose imply (map->board->target · target_in_cam⁻¹ · cam_in_base⁻¹).
"""

from __future__ import annotations

import math
import subprocess

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.rotations import matrix_from_euler_zyx, matrix_from_quaternion, so3_exp
from rpa_common.testing import node_process, resolve, ros_context, set_parameters, wait_for
from sensor_msgs.msg import CameraInfo, Image
from tf2_msgs.msg import TFMessage

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import SimCamera

pytestmark = pytest.mark.ros

COLS, ROWS, SQUARE = 7, 5, 0.028
BOARD = ChessboardTarget(COLS, ROWS, SQUARE)
CAMERA = CameraModel.from_fov(640, 360, 70.0)
FRAME_ID = "tf_test_cam"
CAM_XYZ, CAM_RPY = [0.1, -0.05, -0.02], [170.0, 5.0, -80.0]
BOARD_XYZ, BOARD_RPY = [1.0, 2.0, 0.5], [10.0, -5.0, 30.0]

# tf2's static broadcaster: reliable, transient local, keep last 1 (a late joiner gets the last message).
TF_STATIC_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           history=HistoryPolicy.KEEP_LAST, depth=1)
# ArduPilot's /ap/tf reader (AP_DDS_Topic_Table.h): best effort, volatile, keep last 5.
AP_READER_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                           history=HistoryPolicy.KEEP_LAST, depth=5)


def pose_xyz_rpy_deg(xyz, rpy) -> Pose:
    return Pose(matrix_from_euler_zyx(*(math.radians(a) for a in rpy)), xyz)


def expected_target_in_board() -> Pose:
    """board = target moved to the centre of the inner-corner grid, x kept, y and z flipped."""
    centre = np.array([(COLS - 1) * SQUARE / 2, (ROWS - 1) * SQUARE / 2, 0.0])
    flip = np.diag([1.0, -1.0, -1.0])
    return Pose(flip, -flip @ centre)


def tf_pose(ts) -> Pose:
    t, r = ts.transform.translation, ts.transform.rotation
    return Pose(matrix_from_quaternion([r.x, r.y, r.z, r.w]), [t.x, t.y, t.z])


def msg_pose(m) -> Pose:
    p, q = m.pose.position, m.pose.orientation
    return Pose(matrix_from_quaternion([q.x, q.y, q.z, q.w]), [p.x, p.y, p.z])


def assert_pose_close(a: Pose, b: Pose, tol_m: float = 1e-9, tol_rad: float = 1e-9) -> None:
    assert a.distance_to(b) < tol_m, (a, b)
    assert a.rotation_angle_to(b) < tol_rad, (a, b)


def stamp_key(stamp) -> tuple[int, int]:
    return (stamp.sec, stamp.nanosec)


class Feeder:
    """Publishes rendered images of the board (0.6 m in front of the camera) with increasing stamps."""

    def __init__(self, node) -> None:
        truth = Pose(so3_exp([0.1, -0.1, 0.05]), np.array([0.01, 0.0, 0.6]) - BOARD.center)
        self.gray = cv2.cvtColor(SimCamera(CAMERA, BOARD, supersampling=1).frame_at_pose(truth).image,
                                 cv2.COLOR_BGR2GRAY)
        self.info = CameraInfo()
        CAMERA.fill_msg(self.info)
        self.img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        self.info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        self.sec = 200

    def send_until(self, predicate, tries: int = 200) -> bool:
        for _ in range(tries):
            self.sec += 1
            self.info_pub.publish(self.info)
            self.img_pub.publish(to_msg(self.gray, "mono8", stamp=Time(sec=self.sec, nanosec=250), frame_id=FRAME_ID))
            if wait_for(predicate, 0.15):
                return True
        return predicate()


def static_by_child(msgs: list[TFMessage]) -> dict[str, object]:
    return {ts.child_frame_id: ts for m in msgs for ts in m.transforms}


def test_static_tree_dynamic_vehicle_and_ap_dds_form():
    params = {"camera_xyz_m": CAM_XYZ, "camera_rpy_deg": CAM_RPY, "board_xyz_m": BOARD_XYZ,
              "board_rpy_deg": BOARD_RPY, "camera_frame_id": FRAME_ID, "publish_ap_tf": True}
    with node_process("rpa_vps", "vps_node", params=params) as proc, ros_context("vps_tf") as node:
        feeder = Feeder(node)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        # join /tf_static only once the node has published it: transient local must still deliver it
        assert wait_for(lambda: node.count_publishers("/tf_static") > 0, 20.0), proc.output_lines
        static: list[TFMessage] = []
        node.create_subscription(TFMessage, "/tf_static", static.append, TF_STATIC_QOS)
        dynamic: list[TFMessage] = []
        node.create_subscription(TFMessage, "/tf", dynamic.append, RELIABLE_QOS)
        ap: list[TFMessage] = []
        node.create_subscription(TFMessage, "/ap/tf", ap.append, AP_READER_QOS)
        vehicle: list[PoseStamped] = []
        target: list[PoseStamped] = []
        node.create_subscription(PoseStamped, "vps/vehicle/pose", vehicle.append, RELIABLE_QOS)
        node.create_subscription(PoseStamped, "vps/target/pose", target.append, RELIABLE_QOS)

        assert wait_for(lambda: static, 20.0), "no latched /tf_static for a late subscriber"
        assert len(static) == 1 and len(static[0].transforms) == 3  # one message, as tf2's static broadcaster
        tree = static_by_child(static)
        assert sorted((ts.header.frame_id, c) for c, ts in tree.items()) == [
            ("base_link", FRAME_ID), ("board", "target"), ("map", "board")]
        T_cam_in_base = pose_xyz_rpy_deg(CAM_XYZ, CAM_RPY)
        T_board_in_map = pose_xyz_rpy_deg(BOARD_XYZ, BOARD_RPY)
        assert_pose_close(tf_pose(tree[FRAME_ID]), T_cam_in_base)
        assert_pose_close(tf_pose(tree["board"]), T_board_in_map)
        assert_pose_close(tf_pose(tree["target"]), expected_target_in_board())

        def matched() -> list[tuple]:
            v = {stamp_key(m.header.stamp): m for m in vehicle}
            t = {stamp_key(m.header.stamp): m for m in target}
            a = {stamp_key(m.transforms[0].header.stamp): m for m in list(ap)}
            return [(v[k], t[k], m, a[k]) for m in list(dynamic) if (k := stamp_key(m.transforms[0].header.stamp))
                    in v and k in t and k in a]

        assert feeder.send_until(lambda: len(matched()) >= 3), proc.output_lines[-20:]
        T_target_in_map = T_board_in_map @ expected_target_in_board()
        for v, t, d, a in matched():
            (ts,) = d.transforms
            assert (ts.header.frame_id, ts.child_frame_id) == ("map", "base_link")
            assert_pose_close(tf_pose(ts), msg_pose(v), 1e-12, 1e-9)
            implied = T_target_in_map @ msg_pose(t).inverse() @ T_cam_in_base.inverse()
            assert_pose_close(tf_pose(ts), implied, 1e-6, 1e-6)
            (ats,) = a.transforms  # ArduPilot compares these two names with strcmp
            assert (ats.header.frame_id, ats.child_frame_id) == ("odom", "base_link")
            assert_pose_close(tf_pose(ats), msg_pose(v), 1e-12, 1e-9)
        # the publisher's QoS as ArduPilot's reader expects it
        (info,) = node.get_publishers_info_by_topic("/ap/tf")
        assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert info.qos_profile.durability == DurabilityPolicy.VOLATILE
        (sinfo,) = node.get_publishers_info_by_topic("/tf_static")
        assert sinfo.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL

        # publish_tf is live: off stops /tf while the poses go on
        (r,) = set_parameters(node, "/vps_node", {"publish_tf": False})
        assert r.successful, r.reason
        n_tf = len(dynamic)
        n_vehicle = len(vehicle)
        assert feeder.send_until(lambda: len(vehicle) >= n_vehicle + 3), proc.output_lines[-20:]
        assert wait_for(lambda: len(ap) >= 3, 5.0)
        late = {stamp_key(m.header.stamp) for m in vehicle[n_vehicle + 1:]}
        assert not late & {stamp_key(m.transforms[0].header.stamp) for m in dynamic[n_tf:]}


def test_vehicle_under_odom_with_custom_frame_ids():
    params = {"tf_vehicle_parent": "odom", "odom_frame_id": "odom_vps", "base_frame_id": "uav_base",
              "board_frame_id": "pad", "target_frame_id": "pad_cv", "map_frame_id": "world",
              "camera_frame_id": FRAME_ID}
    with node_process("rpa_vps", "vps_node", params=params) as proc, ros_context("vps_tf_odom") as node:
        feeder = Feeder(node)
        static: list[TFMessage] = []
        dynamic: list[TFMessage] = []
        vehicle: list[PoseStamped] = []
        node.create_subscription(TFMessage, "/tf_static", static.append, TF_STATIC_QOS)
        node.create_subscription(TFMessage, "/tf", dynamic.append, RELIABLE_QOS)
        node.create_subscription(PoseStamped, "vps/vehicle/pose", vehicle.append, RELIABLE_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        assert wait_for(lambda: static, 20.0)
        tree = static_by_child(static)
        assert sorted((ts.header.frame_id, c) for c, ts in tree.items()) == [
            ("pad", "pad_cv"), ("uav_base", FRAME_ID), ("world", "odom_vps"), ("world", "pad")]
        assert_pose_close(tf_pose(tree["odom_vps"]), Pose.identity())
        assert node.count_publishers("/ap/tf") == 0  # off by default

        assert feeder.send_until(lambda: len(dynamic) >= 2 and len(vehicle) >= 2), proc.output_lines[-20:]
        by_stamp = {stamp_key(m.header.stamp): m for m in vehicle}
        for m in dynamic:
            (ts,) = m.transforms
            assert (ts.header.frame_id, ts.child_frame_id) == ("odom_vps", "uav_base")
            if stamp_key(ts.header.stamp) in by_stamp:
                v = by_stamp[stamp_key(ts.header.stamp)]
                assert v.header.frame_id == "world"
                assert_pose_close(tf_pose(ts), msg_pose(v), 1e-12, 1e-9)


@pytest.mark.parametrize("override, words", [
    ("tf_vehicle_parent:=world", "tf_vehicle_parent"),
    ("board_frame_id:=base_link", "frame ids must all differ"),
    ("target_frame_id:=/target", "leading '/'"),
])
def test_bad_tf_parameters_are_one_line_and_exit_2(override, words):
    out = subprocess.run([resolve("rpa_vps", "vps_node"), "--ros-args", "-p", override], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    text = out.stdout + out.stderr
    assert words in text and "Traceback" not in text, text
