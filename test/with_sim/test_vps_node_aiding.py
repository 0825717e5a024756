"""vps_node's attitude aiding through a real rclpy graph: a sensor_msgs/Imu publisher here (as
bridge_node's autopilot/imu), images of a level pad from 2.5 m, and vps/status saying whether each
pose was aided and, when not, why (missing, stale, inconsistent), counted in /diagnostics."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.rotations import quaternion_from_matrix, so3_exp
from rpa_common.testing import node_process, ros_context, wait_for
from sensor_msgs.msg import CameraInfo, Image, Imu

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_interfaces.msg import VpsStatus
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, pose_from_xyz_rpy_deg
from rpa_vps.vps.aiding import AidingState, Attitude
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG

pytestmark = pytest.mark.ros

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.07, 0.0, 0.0, 0.0))
# the node's defaults: camera looking down, the pad level at the map origin
CHAIN = FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG))
T_CAM_IN_TARGET = Pose(so3_exp([0.03, -0.02, 0.4]), BOARD.center + np.array([0.05, -0.04, -2.5]))
TRUTH = T_CAM_IN_TARGET.inverse()
VEHICLE = CHAIN.vehicle(TRUTH)
SIGMA = math.radians(0.3)


class Harness:
    def __init__(self, node) -> None:
        self.node = node
        self.img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        self.info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        self.imu_pub = node.create_publisher(Imu, "autopilot/imu", SENSOR_QOS)
        self.status: list[VpsStatus] = []
        self.poses: list[PoseStamped] = []
        node.create_subscription(VpsStatus, "vps/status", self.status.append, RELIABLE_QOS)
        node.create_subscription(PoseStamped, "vps/vehicle/pose", self.poses.append, RELIABLE_QOS)
        self.counters: dict[str, int] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, RELIABLE_QOS)
        sim = SimCamera(CAMERA, BOARD, effects=Effects(blur_sigma_px=0.6, noise_sigma_dn=1.5, seed=3), supersampling=1)
        self.gray = cv2.cvtColor(sim.frame_at_pose(TRUTH).image, cv2.COLOR_BGR2GRAY)
        self.info = CameraInfo()
        CAMERA.fill_msg(self.info)
        self.sec = 100

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "vps_node: vps":
                self.counters = {kv.key: int(kv.value) for kv in st.values if kv.value.isdigit()}

    def imu(self, stamp: Time, R: np.ndarray) -> Imu:
        m = Imu()
        m.header.stamp = stamp
        m.header.frame_id = "base_link"
        q = quaternion_from_matrix(R)
        m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = (float(v) for v in q)
        m.orientation_covariance = [SIGMA ** 2, 0.0, 0.0, 0.0, SIGMA ** 2, 0.0, 0.0, 0.0, 0.01]
        return m

    def send_until(self, predicate, imu_R: np.ndarray | None = None, imu_offset_s: float = 0.0,
                   timeout_s: float = 20.0) -> bool:
        """Images (and, with ``imu_R``, Imu samples around each image's stamp) until ``predicate``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.sec += 1
            stamp = Time(sec=self.sec, nanosec=0)
            if imu_R is not None:
                for dt in (-0.01, 0.01):
                    t = self.sec + imu_offset_s + dt
                    self.imu_pub.publish(self.imu(Time(sec=int(t), nanosec=round((t % 1) * 1e9)), imu_R))
            # (an Imu that lands after its image leaves that frame unaided: the loop sends another)
            self.info_pub.publish(self.info)
            self.img_pub.publish(to_msg(self.gray, "mono8", stamp=stamp, frame_id="camera_optical_frame"))
            if wait_for(predicate, 0.3):
                return True
        return predicate()

    def last_status(self, state: str) -> bool:
        return bool(self.status) and self.status[-1].detected and self.status[-1].attitude_aiding == state


@pytest.fixture(scope="module")
def graph():
    with node_process("rpa_vps", "vps_node", params={"attitude_max_age_s": 0.05}) as proc, \
            ros_context("vps_aiding") as node:
        h = Harness(node)
        assert wait_for(lambda: node.count_subscribers("autopilot/imu") > 0, 20.0), proc.output_lines
        yield h, proc


def _err(h: Harness) -> float:
    p = h.poses[-1].pose.position
    return float(np.linalg.norm(np.array([p.x, p.y, p.z]) - VEHICLE.t))


def test_1_without_attitude_the_pose_is_unaided_and_says_missing(graph):
    h, proc = graph
    assert h.send_until(lambda: h.last_status("missing")), (proc.output_lines[-10:], h.status[-1:])
    # more unaided poses, until diagnostics has counted several
    assert h.send_until(lambda: h.counters.get("aiding_missing", 0) >= 3), h.counters
    # one WARN, not an INFO line every 2 s: the rest are DEBUG (not shown) and counted
    said = [line for line in proc.output_lines if "attitude aiding: missing" in line]
    assert len(said) == 1 and "[WARN]" in said[0] and "aiding_missing" in said[0], said


def test_2_a_fresh_true_attitude_aids_the_pose(graph):
    h, proc = graph
    unaided = _err(h)
    assert h.send_until(lambda: h.last_status("aided") and len(h.poses) > 0, imu_R=VEHICLE.R), \
        (proc.output_lines[-10:], h.status[-1:])
    # the poses come after their status; wait for this one's
    assert wait_for(lambda: h.poses[-1].header.stamp.sec == h.status[-1].header.stamp.sec, 5.0)
    # against the truth: at least halves the error (this render: 1-2 cm unaided, 0.4-0.8 cm aided at 2.5 m)
    assert _err(h) < 0.5 * unaided and _err(h) < 0.004 * 2.5, (_err(h), unaided)
    # and it is the core's aided pose for this image and attitude, so the node wired stamp and frames right
    pipe = VpsPipeline(BOARD, CHAIN)
    att = Attitude(0.0, quaternion_from_matrix(VEHICLE.R), np.eye(2) * SIGMA ** 2)
    ref = pipe.process(h.gray, CAMERA, 0.0, attitude=(att, AidingState.AIDED))
    p = h.poses[-1].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], ref.vehicle_in_map.t, atol=1e-6)
    assert wait_for(lambda: h.counters.get("aiding_aided", 0) > 0 and h.counters.get("attitudes_received", 0) > 0,
                    5.0)


def test_3_an_attitude_far_from_the_image_stamp_is_stale(graph):
    h, proc = graph
    assert h.send_until(lambda: h.last_status("stale"), imu_R=VEHICLE.R, imu_offset_s=-0.5), \
        (proc.output_lines[-10:], h.status[-1:])


def test_4_an_attitude_that_disagrees_with_the_image_is_refused(graph):
    h, proc = graph
    tilted = so3_exp([math.radians(8.0), 0.0, 0.0]) @ VEHICLE.R
    assert h.send_until(lambda: h.last_status("inconsistent"), imu_R=tilted), (proc.output_lines[-10:], h.status[-1:])
    assert wait_for(lambda: h.counters.get("aiding_inconsistent", 0) > 0, 5.0)
    assert any("attitude aiding: inconsistent" in line for line in proc.output_lines)


def test_5_a_bad_imu_is_counted_and_survived(graph):
    h, proc = graph
    bad = h.imu(Time(sec=h.sec), VEHICLE.R)
    bad.orientation.w = 3.0
    h.imu_pub.publish(bad)
    assert h.send_until(lambda: h.counters.get("bad_attitude", 0) > 0 and h.last_status("aided"), imu_R=VEHICLE.R)
    assert proc.poll() is None
