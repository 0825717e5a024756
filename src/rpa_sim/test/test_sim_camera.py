"""SimCamera: frames along a trajectory, world/target composition, purity in t, timing values."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose, look_at

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.errors import SimError
from rpa_sim.render import Effects, RenderTiming, SimCamera, SimFrame, circle, hover

BOARD = ChessboardTarget(7, 5, 0.03, 0.02)
CAM = CameraModel.from_fov(320, 240, 60.0, D=(-0.1, 0.01, 0, 0, 0))


def test_frame_along_a_trajectory_has_its_ground_truth():
    traj = circle(BOARD, 0.05, 0.35, 2.0)
    sim = SimCamera(CAM, BOARD, traj)
    f = sim.frame(0.25)
    assert isinstance(f, SimFrame) and f.t == 0.25
    expect = traj.pose(0.25).inverse()
    np.testing.assert_allclose(f.T_target_in_cam.as_matrix(), expect.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(f.T_cam_in_target.as_matrix(), traj.pose(0.25).as_matrix(), atol=1e-12)
    ref, _ = cv2.projectPoints(BOARD.object_points, expect.rvec, expect.t, CAM.K, CAM.D)
    np.testing.assert_allclose(f.corners_px, ref.reshape(-1, 2), atol=1e-9)
    assert f.in_view and f.all_corners_visible
    # the board's centre is on the optical axis of a look-at circle: it images at the principal point
    centre_px = CAM.project(f.T_target_in_cam.apply(BOARD.center[None]))[0]
    np.testing.assert_allclose(centre_px, [CAM.cx, CAM.cy], atol=1e-9)


def test_frames_are_a_pure_function_of_time():
    sim = SimCamera(CAM, BOARD, hover(BOARD, 0.4), Effects(noise_sigma_dn=3.0, blur_sigma_px=0.5, seed=5))
    a, b, a2 = sim.frame(1.0), sim.frame(1.5), sim.frame(1.0)
    np.testing.assert_array_equal(a.image, a2.image)
    assert np.any(a.image != b.image)
    assert not np.allclose(a.corners_px, b.corners_px)


def test_target_placed_in_a_world_frame():
    """A board lying on the floor of an ENU world, a camera 1 m above looking down: solvePnP on the
    detected corners gives the composed T_target_in_cam."""
    # target frame: x east, y south, z down (into the floor) -> the front faces up
    R_tw = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    T_target_in_world = Pose(R_tw, [2.0, 3.0, 0.0])
    centre_w = T_target_in_world.apply(BOARD.center)
    cam_pose = look_at(centre_w + np.array([0.05, -0.03, 0.45]), centre_w, up=(0, 1, 0))
    sim = SimCamera(CAM, BOARD, cam_pose, target_pose=T_target_in_world)
    f = sim.frame(0.0)
    np.testing.assert_allclose(f.T_target_in_cam.as_matrix(),
                               (cam_pose.inverse() @ T_target_in_world).as_matrix(), atol=1e-12)
    g = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
    ok, c = cv2.findChessboardCorners(g, BOARD.pattern_size)
    assert ok
    c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (3, 50, 1e-4)).reshape(-1, 2)
    if np.linalg.norm(c[0] - f.corners_px[0]) > np.linalg.norm(c[-1] - f.corners_px[0]):
        c = c[::-1]
    ok, rvec, tvec = cv2.solvePnP(BOARD.object_points, c, CAM.K, CAM.D)
    est = Pose.from_rvec_tvec(rvec, tvec)
    assert est.distance_to(f.T_target_in_cam) < 2e-3
    # and the camera's world position comes back through the known target pose
    cam_in_world = T_target_in_world @ est.inverse()
    assert np.linalg.norm(cam_in_world.t - cam_pose.t) < 3e-3


def test_render_timing_and_realtime_decision():
    t = RenderTiming(median_s=0.010, p90_s=0.020, max_s=0.030, n=10)
    assert t.max_fps == pytest.approx(100.0)
    assert t.realtime_capable(30.0)  # 20 ms <= 0.8 * 33.3 ms
    assert not t.realtime_capable(45.0)  # 20 ms > 0.8 * 22.2 ms
    sim = SimCamera(CameraModel.from_fov(64, 48, 60.0), BOARD, supersampling=1)
    ok, timing = sim.realtime_capable(30.0, n=3)
    assert timing.n == 3 and 0 < timing.median_s <= timing.p90_s <= timing.max_s
    assert ok == timing.realtime_capable(30.0)


@pytest.mark.parametrize("kw", [dict(effects="noise"), dict(target_pose=np.eye(4)), dict(trajectory=42)])
def test_bad_sim_config_raises(kw):
    with pytest.raises(SimError):
        SimCamera(CameraModel.from_fov(64, 48, 60.0), BOARD, **kw)


def test_bad_inputs_raise():
    sim = SimCamera(CameraModel.from_fov(64, 48, 60.0), BOARD, supersampling=1)
    with pytest.raises(SimError):
        sim.frame_at_pose("pose")
    with pytest.raises(SimError):
        sim.measure_render_time(0)
    with pytest.raises(SimError):
        SimCamera("camera", BOARD)
    with pytest.raises(SimError):
        SimCamera(CameraModel.from_fov(64, 48, 60.0), "board")
