"""camera_node (sim) -> vps_node -> this process: the VPS error against the sim's ground truth.

Three processes, real topics: camera_node renders a 7 x 5, 28 mm board hovering 0.8 m in
front of a 640 x 360 camera with distortion and noise, and publishes the exact target pose
on ``camera/ground_truth/target_pose`` with the image's stamp; vps_node estimates it from
``camera/image_raw`` + ``camera/camera_info``. Pairs are matched by stamp.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS
from rpa_common.stamps import header_stamp_ns
from rpa_common.testing import node_process, ros_context, wait_for

from rpa_interfaces.msg import VpsStatus

pytestmark = pytest.mark.ros

CAMERA_PARAMS = {
    "source": "sim", "fps": 15.0, "width": 640, "height": 360, "encoding": "mono8", "frame_id": "cam0_optical",
    "board_inner_cols": 7, "board_inner_rows": 5, "board_square_size_m": 0.028, "sim_trajectory": "hover",
    "sim_distance_m": 0.8, "sim_noise_sigma_dn": 1.0, "sim_blur_sigma_px": 0.5,
    "sim_distortion": [-0.2, 0.04, 0.0, 0.0, 0.0],
}
VPS_PARAMS = {"board_inner_cols": 7, "board_inner_rows": 5, "board_square_size_m": 0.028}


def _pose(p) -> Pose:
    o = p.orientation
    return Pose.from_quaternion([o.x, o.y, o.z, o.w], [p.position.x, p.position.y, p.position.z])


def test_vps_pose_matches_sim_ground_truth_across_processes():
    truth: dict[int, PoseStamped] = {}
    est: dict[int, PoseStamped] = {}
    vehicle: dict[int, PoseWithCovarianceStamped] = {}
    status: list[VpsStatus] = []
    with (node_process("rpa_camera", "camera_node", params=CAMERA_PARAMS) as cam,
          node_process("rpa_vps", "vps_node", params=VPS_PARAMS) as vps,
          ros_context("vps_graph") as node):
        node.create_subscription(PoseStamped, "camera/ground_truth/target_pose",
                                 lambda m: truth.__setitem__(header_stamp_ns(m), m), RELIABLE_QOS)
        node.create_subscription(PoseStamped, "vps/target/pose", lambda m: est.__setitem__(header_stamp_ns(m), m),
                                 RELIABLE_QOS)
        node.create_subscription(PoseWithCovarianceStamped, "vps/vehicle/pose_cov",
                                 lambda m: vehicle.__setitem__(header_stamp_ns(m), m), RELIABLE_QOS)
        node.create_subscription(VpsStatus, "vps/status", status.append, RELIABLE_QOS)
        ok = wait_for(lambda: len(set(est) & set(truth)) >= 20, 60.0)
        assert ok, (len(est), len(truth), cam.output_lines[-10:], vps.output_lines[-10:])
    matched = sorted(set(est) & set(truth))
    errs, rots = [], []
    for k in matched:
        e, t = _pose(est[k].pose), _pose(truth[k].pose)
        errs.append(np.linalg.norm(e.t - t.t) / np.linalg.norm(t.t))
        rots.append(math.degrees(e.rotation_angle_to(t)))
        assert est[k].header.frame_id == truth[k].header.frame_id == "cam0_optical"
    assert np.mean(errs) < 0.005 and max(errs) < 0.01, errs  # under 1 % of range, every frame
    assert np.median(rots) < 1.0, rots
    assert set(matched) & set(vehicle), "vehicle poses carry the same stamps"
    assert all(v.header.frame_id == "map" for v in vehicle.values())
    assert status and all(s.track_state in ("acquired", "lost") for s in status)
    assert status[-1].track_state == "acquired"
