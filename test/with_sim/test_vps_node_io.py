"""vps_node in its own process, fed and observed through a real rclpy graph from this one.

Covers the topic contract (names, frame_ids, stamps, values against the render's truth) and
bad input: images before any camera_info (a late camera_info), NaN camera_info, a wrong
encoding and mismatched sizes are each logged, counted in /diagnostics and survived.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.rotations import so3_exp
from rpa_common.testing import node_process, ros_context, wait_for
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_interfaces.msg import VpsStatus
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import DetectorPath

pytestmark = pytest.mark.ros

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(640, 360, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
R_TRUE = so3_exp([0.25, -0.15, 0.05])
TRUTH = Pose(R_TRUE, np.array([0.02, -0.01, 0.7]) - R_TRUE @ BOARD.center)
FRAME_ID = "test_cam_optical_frame"


class Harness:
    def __init__(self, node) -> None:
        self.node = node
        self.img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        self.info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        self.got: dict[str, list] = {k: [] for k in ("target", "target_cov", "vehicle", "vehicle_cov", "status")}
        for key, typ, topic in (("target", PoseStamped, "vps/target/pose"),
                                ("target_cov", PoseWithCovarianceStamped, "vps/target/pose_cov"),
                                ("vehicle", PoseStamped, "vps/vehicle/pose"),
                                ("vehicle_cov", PoseWithCovarianceStamped, "vps/vehicle/pose_cov"),
                                ("status", VpsStatus, "vps/status")):
            node.create_subscription(typ, topic, lambda m, k=key: self.got[k].append(m), RELIABLE_QOS)
        self.counters: dict[str, int] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, RELIABLE_QOS)
        gray = cv2.cvtColor(SimCamera(CAMERA, BOARD, effects=Effects(noise_sigma_dn=1.0), supersampling=1)
                            .frame_at_pose(TRUTH).image, cv2.COLOR_BGR2GRAY)
        self.gray = gray
        self.sec = 100

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "vps_node: vps":
                self.counters = {kv.key: int(kv.value) for kv in st.values if kv.value.isdigit()}

    def info(self, model: CameraModel | None = None, nan: bool = False) -> CameraInfo:
        m = CameraInfo()
        (model or CAMERA).fill_msg(m)
        if nan:
            k = list(m.k)
            k[0] = math.nan
            m.k = k
        m.header.frame_id = FRAME_ID
        return m

    def image(self, gray: np.ndarray | None = None, encoding: str = "mono8") -> Image:
        self.sec += 1
        msg = to_msg(self.gray if gray is None else gray, "mono8", stamp=Time(sec=self.sec, nanosec=500),
                     frame_id=FRAME_ID)
        msg.encoding = encoding
        return msg

    def send_until(self, make, predicate, info: CameraInfo | None = None, timeout_s: float = 15.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if info is not None:
                self.info_pub.publish(info)
            self.img_pub.publish(make())
            if wait_for(predicate, 0.15):
                return True
        return predicate()


@pytest.fixture(scope="module")
def graph():
    with node_process("rpa_vps", "vps_node", params={"track_timeout_s": 0.5}) as proc, ros_context("vps_io") as node:
        h = Harness(node)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        yield h, proc


def test_1_images_before_camera_info_are_counted_and_skipped(graph):
    h, proc = graph
    assert h.send_until(h.image, lambda: h.counters.get("no_camera_info", 0) > 0)
    assert not h.got["target"]
    assert any("no valid camera_info" in line for line in proc.output_lines)


def test_2_nan_camera_info_is_refused(graph):
    h, proc = graph
    assert h.send_until(h.image, lambda: h.counters.get("bad_camera_info", 0) > 0, info=h.info(nan=True))
    assert not h.got["target"]
    assert any("camera_info refused" in line for line in proc.output_lines)


def test_3_late_valid_camera_info_starts_the_poses_with_the_contract(graph):
    h, proc = graph
    sent: dict[int, Image] = {}

    def make():
        m = h.image()
        sent[m.header.stamp.sec] = m
        return m

    assert h.send_until(make, lambda: len(h.got["vehicle_cov"]) >= 2 and len(h.got["target_cov"]) >= 2,
                        info=h.info()), proc.output_lines[-20:]
    t = h.got["target"][-1]
    assert t.header.frame_id == FRAME_ID
    assert t.header.stamp.sec in sent and t.header.stamp.nanosec == 500  # the image's capture stamp
    p, q = t.pose.position, t.pose.orientation
    assert (p.x, p.y, p.z) == pytest.approx(tuple(TRUTH.t), abs=3e-3)
    q_true = TRUTH.to_quaternion()
    assert abs(float(np.dot([q.x, q.y, q.z, q.w], q_true))) > math.cos(math.radians(1.0) / 2)
    v = h.got["vehicle_cov"][-1]
    assert v.header.frame_id == "map"
    cov = np.array(v.pose.covariance).reshape(6, 6)
    assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)
    # the default map: board flat, face up, centred, so the height is the camera's distance to
    # the board plane along its normal (target z, R[:, 2] in the camera frame)
    height = float(R_TRUE[:, 2] @ (TRUTH.t + R_TRUE @ BOARD.center))
    assert v.pose.pose.position.z == pytest.approx(height, abs=0.01)
    st = h.got["status"][-1]
    assert st.detected and st.track_state == "acquired" and st.reprojection_error_px < 0.5
    assert st.detector_path in set(DetectorPath) and st.latency_ms > 0


def test_4_wrong_encoding_and_mismatched_size_are_counted_and_survived(graph):
    h, proc = graph
    assert h.send_until(lambda: h.image(encoding="yuv422"), lambda: h.counters.get("bad_image", 0) > 0)
    small = cv2.resize(h.gray, (320, 180))
    assert h.send_until(lambda: h.image(small), lambda: h.counters.get("size_mismatch", 0) > 0)
    assert any("unsupported image encoding" in line for line in proc.output_lines)
    assert any("image is 320x180 but camera_info is 640x360" in line for line in proc.output_lines)
    n = len(h.got["target"])
    assert h.send_until(h.image, lambda: len(h.got["target"]) > n + 1)  # still alive and working
    assert proc.poll() is None


def test_5_frames_without_the_board_report_lost_then_reacquire_with_a_reset(graph):
    h, _ = graph
    blank = np.full_like(h.gray, 110)
    assert h.send_until(lambda: h.image(blank),
                        lambda: bool(h.got["status"]) and h.got["status"][-1].track_state == "lost")
    before = h.got["status"][-1].reset_counter
    assert h.send_until(h.image, lambda: h.got["status"][-1].detected)
    assert h.got["status"][-1].reset_counter == (before + 1) % 256
