"""The ChArUco pad through the VPS: correspondences and pose from rendered partial views against the
renderer's truth, no half-turn ambiguity, the pipeline's track over a descent, and vps_node's
target_type parameter."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose, look_at
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget, nested_pad
from rpa_sim.render import SimCamera, landing
from rpa_vps.vps.charuco import CharucoDetector, CharucoPath
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, FrameChain, pose_from_xyz_rpy_deg
from rpa_vps.vps.pipeline import VpsPipeline
from rpa_vps.vps.pose import solve_pose

CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.05, 0.0, 0.0, 0.0))
PAD = nested_pad()


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, PAD, supersampling=2)


def _gray(sim: SimCamera, T_target_in_cam: Pose):
    f = sim.frame_at_pose(T_target_in_cam)
    return cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), f


def _view(height_m: float, dx: float, dy: float, yaw_deg: float = 0.0) -> Pose:
    """T_target_in_cam: the camera ``height_m`` above the pad at (dx, dy) off its centre, looking
    down at a point beside the centre, turned ``yaw_deg`` about its optical axis."""
    eye = PAD.center + np.array([dx, dy, -height_m])
    cam = look_at(eye, PAD.center + np.array([0.3 * dx, 0.3 * dy, 0.0]), up=(0.0, -1.0, 0.0))
    return Pose(cam.R @ so3_exp([0.0, 0.0, math.radians(yaw_deg)]), cam.t).inverse()


@pytest.mark.parametrize("height_m, dx, dy", [(0.16, 0.02, -0.01), (0.25, 0.12, 0.05), (0.6, 0.35, 0.2),
                                              (2.5, 0.4, -0.3)])
def test_partial_views_give_correct_correspondences_and_pose(sim, height_m, dx, dy):
    T = _view(height_m, dx, dy, yaw_deg=25.0)
    gray, f = _gray(sim, T)
    det = CharucoDetector(PAD).detect(gray)
    assert det is not None and det.path == CharucoPath.CHARUCO
    err = np.linalg.norm(det.corners - f.corners_px[det.ids], axis=1)
    assert np.median(err) < 0.1 and err.max() < 0.5
    np.testing.assert_allclose(det.object_points, PAD.object_points[det.ids])
    if height_m < 1.0:
        assert not f.in_view  # the pad overflows the frame
    est = solve_pose(det.object_points, det.corners, CAMERA)
    dist = float(np.linalg.norm(T.t))
    assert np.linalg.norm(est.t - T.t) < 2e-3 * dist
    assert math.degrees(Pose(est.R, est.t).rotation_angle_to(T)) < 0.3


@pytest.mark.parametrize("height_m", [0.2, 1.5])
def test_no_half_turn_ambiguity(sim, height_m):
    """The pad turned 180 degrees about its normal: the pose turns with it (a 7x5 chessboard's
    grid cannot tell the two apart, the markers can)."""
    for yaw in (0.0, 180.0):
        T = _view(height_m, 0.01, 0.01, yaw_deg=yaw)
        gray, _ = _gray(sim, T)
        det = CharucoDetector(PAD).detect(gray)
        est = solve_pose(det.object_points, det.corners, CAMERA)
        assert math.degrees(Pose(est.R, est.t).rotation_angle_to(T)) < 0.3, yaw
        assert np.linalg.norm(est.t - T.t) < 2e-3 * np.linalg.norm(T.t), yaw
    # the half-turned truth is far from the unturned one: the check above could fail
    assert math.degrees(_view(height_m, 0.01, 0.01, 180.0).rotation_angle_to(_view(height_m, 0.01, 0.01))) > 170


def test_nothing_to_see_is_no_detection(sim):
    assert CharucoDetector(PAD).detect(np.full((720, 1280), 120, np.uint8)) is None
    gray, _ = _gray(sim, Pose(np.eye(3), [0.0, 0.0, 40.0]))  # markers of a few pixels
    assert CharucoDetector(PAD).detect(gray) is None


def test_pipeline_holds_the_pad_over_a_descent_to_touchdown():
    traj = landing(PAD, 4.0, 0.15, 10.0)
    sim = SimCamera(CAMERA, PAD, traj, supersampling=1)
    pipe = VpsPipeline(PAD, FrameChain(PAD, pose_from_xyz_rpy_deg([0.0, 0.0, 0.0], CAMERA_DOWN_RPY_DEG)))
    got, heights = [], []
    for t in np.linspace(0.0, 10.0, 26):
        f = sim.frame(float(t))
        res = pipe.process(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), sim.camera, float(t))
        heights.append(-traj.pose(float(t)).t[2])
        assert res.detected, (t, heights[-1], res.rejected_reason)
        assert str(res.detector_path) == "charuco"
        got.append(np.linalg.norm(res.target_in_cam.t - f.T_target_in_cam.t) / np.linalg.norm(f.T_target_in_cam.t))
    got, heights = np.array(got), np.array(heights)
    assert got.max() < 0.01 and got[heights < 1.0].max() < 0.002, (got, heights)
    assert heights.min() == pytest.approx(0.15) and heights.max() == pytest.approx(4.0)
    assert pipe.reset_counter == 0


def test_pipeline_keeps_the_chessboard_path():
    board = ChessboardTarget(7, 5, 0.028)
    pipe = VpsPipeline(board, FrameChain(board, pose_from_xyz_rpy_deg([0.0, 0.0, 0.0], CAMERA_DOWN_RPY_DEG)))
    T = Pose(np.eye(3), np.array([0.0, 0.0, 0.5]) - board.center)
    gray = cv2.cvtColor(SimCamera(CAMERA, board, supersampling=1).frame_at_pose(T).image, cv2.COLOR_BGR2GRAY)
    res = pipe.process(gray, CAMERA, 0.0)
    assert res.detected and str(res.detector_path) != "charuco"
    assert np.linalg.norm(res.target_in_cam.t - T.t) < 2e-3


@pytest.mark.ros
def test_vps_node_target_type_charuco_publishes_the_pads_pose():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from rpa_common.testing import node_process, ros_context, wait_for
    from sensor_msgs.msg import CameraInfo, Image

    from rpa_camera.image_codec import to_msg
    from rpa_interfaces.msg import VpsStatus

    cam = CameraModel.from_fov(640, 360, 70.0)
    T = _view(0.3, 0.05, 0.02, yaw_deg=150.0)  # a partial view, turned more than a quarter
    gray = cv2.cvtColor(SimCamera(cam, PAD, supersampling=1).frame_at_pose(T).image, cv2.COLOR_BGR2GRAY)
    info = CameraInfo()
    cam.fill_msg(info)
    got: dict[str, list] = {"target": [], "status": []}
    with node_process("rpa_vps", "vps_node", params={"target_type": "charuco"}) as proc, \
            ros_context("vps_charuco") as node:
        node.create_subscription(PoseStamped, "vps/target/pose", got["target"].append, RELIABLE_QOS)
        node.create_subscription(VpsStatus, "vps/status", got["status"].append, RELIABLE_QOS)
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        for sec in range(1, 200):
            info_pub.publish(info)
            img_pub.publish(to_msg(gray, "mono8", stamp=Time(sec=sec), frame_id="cam"))
            if wait_for(lambda: got["target"] and any(s.detector_path == "charuco" for s in got["status"]), 0.15):
                break
        assert got["target"], proc.output_lines[-20:]
        p = got["target"][-1].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], T.t, atol=2e-3)
        assert any("ChArUco 8x8 squares" in line for line in proc.output_lines)


@pytest.mark.ros
def test_vps_node_refuses_a_bad_pad_with_one_line():
    import subprocess

    from rpa_common.testing import resolve

    out = subprocess.run([resolve("rpa_vps", "vps_node"), "--ros-args", "-p", "target_type:=charuco",
                          "-p", "charuco_marker_size_m:=0.2"], capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    text = (out.stdout + out.stderr).strip()
    assert "Traceback" not in text and "marker_size_m" in text and "smaller" in text
