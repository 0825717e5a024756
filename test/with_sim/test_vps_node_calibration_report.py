"""vps_node's ``calibration_report``: the covariance takes the calibration's own 1-sigma from calibrate_camera's
report (issue 21 item 3), the fixed ``cov_focal_sigma_rel`` / ``cov_principal_sigma_px`` without one; a report
that gives none is one line and exit 2 at startup."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.testing import node_process, resolve, ros_context, wait_for
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import to_msg
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, pose_from_xyz_rpy_deg
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG
from rpa_vps.vps.pipeline import PipelineConfig
from rpa_vps.vps.pose import CovarianceModel

pytestmark = pytest.mark.ros

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(640, 360, 70.0)
SIGMA = (4.0, 3.0, 6.0, 5.0)  # large, so the calibration term dominates and cannot be missed


def _target_cov(params: dict) -> np.ndarray:
    truth = Pose(np.eye(3), np.array([0.05, 0.0, 1.2]) - BOARD.center)
    gray = cv2.cvtColor(SimCamera(CAMERA, BOARD, supersampling=1).frame_at_pose(truth).image, cv2.COLOR_BGR2GRAY)
    info = CameraInfo()
    CAMERA.fill_msg(info)
    got: list = []
    with node_process("rpa_vps", "vps_node", params={"attitude_aiding": False, **params}) as proc, \
            ros_context("vps_calib_report") as node:
        node.create_subscription(PoseWithCovarianceStamped, "vps/target/pose_cov", got.append, RELIABLE_QOS)
        img_pub = node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, "camera/camera_info", SENSOR_QOS)
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0, 20.0), proc.output_lines
        for sec in range(100, 300):
            info_pub.publish(info)
            img_pub.publish(to_msg(gray, "mono8", stamp=Time(sec=sec), frame_id="cam"))
            if wait_for(lambda: len(got) >= 1, 0.15):
                break
        assert got, proc.output_lines[-20:]
    return np.array(got[0].pose.covariance).reshape(6, 6), gray


def _offline(gray: np.ndarray, model: CovarianceModel) -> np.ndarray:
    """The first frame through the pipeline with ``model`` (the node's first frame: a fresh noise history)."""
    pipe = VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_DOWN_RPY_DEG)),
                       PipelineConfig(covariance=model))
    return pipe.process(gray, CAMERA, 100.0).target_cov


def test_the_published_covariance_follows_the_calibration_report(tmp_path: Path):
    report = tmp_path / "cam_report.json"
    report.write_text(json.dumps({"camera": {"fx": CAMERA.fx, "std": dict(zip(("fx", "fy", "cx", "cy"), SIGMA,
                                                                              strict=True))}}))
    with_report, gray = _target_cov({"calibration_report": str(report)})
    fallback, _ = _target_cov({})
    np.testing.assert_allclose(with_report, _offline(gray, CovarianceModel(intrinsics_sigma_px=SIGMA)), rtol=1e-5,
                               atol=1e-14)
    np.testing.assert_allclose(fallback, _offline(gray, CovarianceModel()), rtol=1e-5, atol=1e-14)
    # the report's sigma (4-6 px) is far above the fallback's (0.1 % of f ~ 0.46 px, 0.1 px): a wider covariance
    assert np.all(np.diag(with_report)[:3] > 3 * np.diag(fallback)[:3])


@pytest.mark.parametrize("content, words", [(None, "cannot read calibration report"),
                                             ('{"camera": {"std": null}}', "has no camera.std")])
def test_a_report_without_sigma_is_one_line_and_exit_2(tmp_path: Path, content, words):
    report = tmp_path / "r.json"
    if content is not None:
        report.write_text(content)
    out = subprocess.run([resolve("rpa_vps", "vps_node"), "--ros-args", "-p", f"calibration_report:={report}"],
                         capture_output=True, text=True, timeout=60)
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    assert words in text and "calibration_report" in text and "Traceback" not in text, text
