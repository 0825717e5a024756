"""camera_node with rpa_sim's registered source (source:=sim), in its own process, observed through a real rclpy
graph from this one: its ground truth matches its image, /clock carries the sim clock, and the sim's renamed
parameters are refused in one line."""

from __future__ import annotations

import math
import subprocess

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.stamps import header_stamp_ns, stamp_ns
from rpa_common.testing import node_process, resolve, ros_context, wait_for
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.image_codec import image_to_array, to_gray

pytestmark = pytest.mark.ros


def test_a_renamed_sim_parameter_exits_2_with_one_line() -> None:
    cmd = [resolve("rpa_camera", "camera_node"), "--ros-args", "-p", "source:=sim", "-p", "sim_board_cols:=7"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1, lines
    assert "parameter 'sim_board_cols' was renamed to 'board_inner_cols'" in lines[0]


@pytest.mark.slow
def test_sim_source_publishes_ground_truth_that_matches_the_image() -> None:
    params = {"source": "sim", "fps": 10.0, "width": 640, "height": 480, "encoding": "bgr8",
              "frame_id": "sim_optical_frame", "sim_trajectory": "hover", "sim_timing": "sim_time"}
    images: list[Image] = []
    infos: list[CameraInfo] = []
    poses: list[PoseStamped] = []
    clocks: list[Clock] = []
    with ros_context("camera_node_sim_test") as node:
        node.create_subscription(Image, "camera/image_raw", images.append, SENSOR_QOS)
        node.create_subscription(CameraInfo, "camera/camera_info", infos.append, SENSOR_QOS)
        node.create_subscription(PoseStamped, "camera/ground_truth/target_pose", poses.append, RELIABLE_QOS)
        node.create_subscription(Clock, "/clock", clocks.append, RELIABLE_QOS)

        def matched() -> list[tuple[Image, CameraInfo, PoseStamped]]:
            info_by = {header_stamp_ns(m): m for m in infos}
            pose_by = {header_stamp_ns(m): m for m in poses}
            return [(i, info_by[s], pose_by[s]) for i in images
                    if (s := header_stamp_ns(i)) in info_by and s in pose_by]

        with node_process("rpa_camera", "camera_node", params=params) as proc:
            assert wait_for(lambda: len(matched()) >= 2 and clocks, 60.0), "\n".join(proc.output_lines)

    img, info, pose = matched()[0]
    assert pose.header.frame_id == "sim_optical_frame" == img.header.frame_id
    clock_ns = {stamp_ns(c.clock) for c in clocks}
    assert any(header_stamp_ns(i) in clock_ns for i, _, _ in matched())  # /clock carries the sim clock
    # the sim's true model: 70 deg HFOV, the default plumb_bob lens
    fx = 640 / (2 * math.tan(math.radians(35.0)))
    np.testing.assert_allclose(np.asarray(info.k)[[0, 2, 4, 5]], [fx, 319.5, fx, 239.5])
    np.testing.assert_allclose(info.d, [-0.25, 0.05, 0.0, 0.0, 0.0])

    # An independent estimate from the image: detect the 9x6 board (0.04 m squares) and solvePnP.
    grey = to_gray(image_to_array(img), img.encoding)
    found, corners = cv2.findChessboardCorners(grey, (9, 6))
    assert found
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
    obj = np.array([[c * 0.04, r * 0.04, 0.0] for r in range(6) for c in range(9)])
    K, D = np.asarray(info.k).reshape(3, 3), np.asarray(info.d)
    p, o = pose.pose.position, pose.pose.orientation
    truth = Pose.from_quaternion([o.x, o.y, o.z, o.w], [p.x, p.y, p.z])
    assert truth.t[2] > 0.1  # the target is in front of the camera (optical z forward)
    errors = []
    for pts in (corners, corners[::-1].copy()):  # the detector may number the corners from either end
        _, rvec, tvec = cv2.solvePnP(obj, pts, K, D)
        est = Pose.from_rvec_tvec(rvec, tvec)
        errors.append((est.distance_to(truth), math.degrees(est.rotation_angle_to(truth))))
    dist_m, angle_deg = min(errors)
    assert dist_m < 0.005 and angle_deg < 1.0, errors


@pytest.mark.slow
def test_the_lens_cover_is_a_live_parameter_that_darkens_the_frames() -> None:
    # what the SITL camera-loss flight does: ros2 param set /camera_node sim_lens_covered true, then false
    from rpa_common.testing import set_parameters

    params = {"source": "sim", "fps": 10.0, "width": 320, "height": 240, "encoding": "mono8",
              "sim_timing": "sim_time", "sim_supersampling": 1}
    images: list[Image] = []
    with ros_context("camera_node_cover_test") as node:
        node.create_subscription(Image, "camera/image_raw", images.append, SENSOR_QOS)
        with node_process("rpa_camera", "camera_node", params=params) as proc:
            log = lambda: "\n".join(proc.output_lines)  # noqa: E731
            assert wait_for(lambda: len(images) >= 2, 60.0), log()
            assert image_to_array(images[-1]).std() > 30  # the pad is in view
            res = set_parameters(node, "/camera_node", {"sim_lens_covered": True})
            assert all(r.successful for r in res), [r.reason for r in res]
            n = len(images)
            assert wait_for(lambda: len(images) >= n + 4 and image_to_array(images[-1]).max() < 20, 20.0), log()
            set_parameters(node, "/camera_node", {"sim_lens_covered": False})
            n = len(images)
            assert wait_for(lambda: len(images) >= n + 4 and image_to_array(images[-1]).std() > 30, 20.0), log()
            assert any("sim_lens_covered: now True" in ln for ln in proc.output_lines), log()
