"""The SITL loop's pure parts: geodesy, the truth filter and prediction, the camera's frame chain,
the scenarios' geometry and the binary lookup (no SITL needed)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from rpa_common.errors import UserError
from rpa_common.rotations import matrix_from_euler_zyx, so3_exp

from rpa_camera.target import target_from_params
from rpa_sim.sitl import runner
from rpa_sim.sitl.scenarios import _cross_track, square_corners
from rpa_sim.sitl.trajectory import SitlTrajectory
from rpa_sim.sitl.truth import TruthFilter, TruthHistory, TruthState, ned_from_geodetic
from rpa_vps.vps.frames import FrameChain, pose_from_xyz_rpy_deg

HOME = (-35.3632621e7, 149.1652374e7, 584.0)


def _haversine_m(lat1, lon1, lat2, lon2, r=6378137.0):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(math.sqrt(a))


@pytest.mark.parametrize(("dn", "de"), [(10.0, 0.0), (0.0, 10.0), (-70.0, 40.0), (0.01, -0.02)])
def test_ned_from_geodetic_matches_great_circle_distance(dn, de):
    # offsets built by the inverse of a sphere's local scaling; the distance is checked by haversine
    lat = HOME[0] + dn / 0.011131884502145034
    lon = HOME[1] + de / (0.011131884502145034 * math.cos(math.radians(HOME[0] * 1e-7)))
    ned = ned_from_geodetic(lat, lon, 586.5, *HOME)
    d = _haversine_m(HOME[0] * 1e-7, HOME[1] * 1e-7, lat * 1e-7, lon * 1e-7)
    assert np.hypot(ned[0], ned[1]) == pytest.approx(d, rel=2e-4, abs=1e-6)
    assert ned[0] == pytest.approx(dn, abs=1e-4 * max(1.0, abs(dn)))
    assert ned[2] == pytest.approx(-2.5)


def test_truth_filter_removes_the_quantisation_of_lat_lon_int():
    # a vehicle drifting at 3 cm/s with a 2 cm, 0.4 Hz sway, sampled at 50 Hz; SITL's lat_int steps 1.1 cm
    step = 0.011131884502145034
    rng = np.random.default_rng(1)
    filt = TruthFilter()
    raw_err, filt_err = [], []
    for k in range(3000):
        t = k / 50.0 + rng.normal(0, 0.002)
        p = np.array([0.03 * t + 0.02 * math.sin(2.5 * t), -0.01 * t, -1.5])
        v = np.array([0.03 + 0.05 * math.cos(2.5 * t), -0.01, 0.0])
        q = p.copy()
        q[:2] = np.round(p[:2] / step) * step
        est = filt.update(t, q, v)
        if k > 300:
            raw_err.append(np.linalg.norm(q[:2] - p[:2]))
            filt_err.append(np.linalg.norm(est[:2] - p[:2]))
    assert np.sqrt(np.mean(np.square(raw_err))) > 0.004
    assert np.sqrt(np.mean(np.square(filt_err))) < 0.001
    assert max(filt_err) < 0.002


def test_truth_filter_restarts_on_a_jump():
    filt = TruthFilter()
    filt.update(0.0, np.zeros(3), np.zeros(3))
    assert np.allclose(filt.update(0.02, np.array([5.0, 0, 0]), np.zeros(3)), [5.0, 0, 0])


def test_truth_prediction_follows_velocity_and_body_rate():
    R0 = matrix_from_euler_zyx(0.1, -0.05, 0.7)
    from rpa_common.rotations import quat_wxyz_from_xyzw, quaternion_from_matrix

    s = TruthState(10.0, np.array([1.0, 2.0, -3.0]), np.array([0.5, -1.0, 0.2]),
                   quat_wxyz_from_xyzw(quaternion_from_matrix(R0)), np.array([0.0, 0.0, 0.5]))
    assert np.allclose(s.R_ned_frd, R0)
    p, R = s.predict(10.2)
    assert np.allclose(p, [1.1, 1.8, -2.96])
    assert np.allclose(R, R0 @ so3_exp([0, 0, 0.1]))
    h = TruthHistory()
    h.add(s)
    h.add(TruthState(9.0, *([np.zeros(3)] * 2), np.array([1.0, 0, 0, 0]), np.zeros(3)))  # older: ignored
    assert h.received == 1
    assert np.allclose(h.at(10.2)[0], p)


def _trajectory(state: TruthState, pad_z: float = -0.15) -> SitlTrajectory:
    board = target_from_params({"target_type": "charuco"})
    traj = SitlTrajectory(board, "tcp:127.0.0.1:1", HOME_DEG, board_xyz_m=(0, 0, pad_z), connect=False)
    traj.link.history.add(state)
    return traj


HOME_DEG = (-35.3632621, 149.1652374, 584.0)


def test_the_camera_sees_what_vps_nodes_frame_chain_inverts():
    # a tilted, yawed vehicle off the pad: the camera pose the sim renders from must give back, through
    # vps_node's own FrameChain (the other direction), the same base_link in map
    from rpa_common.rotations import quat_wxyz_from_xyzw, quaternion_from_matrix

    R = matrix_from_euler_zyx(math.radians(4), math.radians(-3), math.radians(-7))  # FRD in NED
    s = TruthState(100.0, np.array([0.3, -0.2, -1.5]), np.zeros(3), quat_wxyz_from_xyzw(quaternion_from_matrix(R)),
                   np.zeros(3))
    traj = _trajectory(s)
    traj.bind_clock(100.0)
    T_cam_in_target = traj.pose(0.0)
    board = target_from_params({"target_type": "charuco"})
    chain = FrameChain(board, pose_from_xyz_rpy_deg((0, 0, 0), (180, 0, -90)),
                       pose_from_xyz_rpy_deg((0, 0, -0.15), (0, 0, 0)))
    base = chain.vehicle(T_cam_in_target.inverse())
    assert np.allclose(base.t, [-0.2, 0.3, 1.5], atol=1e-9)  # ENU: east, north, up
    # level and over the centre: the pad's centre lies on the optical axis, 1.65 m ahead
    level = TruthState(100.0, np.array([0.0, 0.0, -1.5]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    T = _trajectory(level).pose(0.0).inverse()  # target in camera
    centre_in_cam = T.R @ board.center + T.t
    assert np.allclose(centre_in_cam, [0, 0, 1.65], atol=1e-9)


def test_square_corners_and_cross_track():
    corners = square_corners(0.8)
    assert np.allclose(corners[0], corners[-1]) and np.allclose(np.abs(corners), 0.4)
    assert np.allclose(np.linalg.norm(np.diff(corners, axis=0), axis=1), 0.8)  # four legs of the side
    assert _cross_track(np.array([0.4, 0.1]), corners) == pytest.approx(0.0)
    assert _cross_track(np.array([0.0, 0.0]), corners) == pytest.approx(0.4)
    assert _cross_track(np.array([0.5, 0.5]), corners) == pytest.approx(math.hypot(0.1, 0.1))


def test_find_binary_says_how_to_get_sitl(tmp_path, monkeypatch):
    monkeypatch.setenv(runner.ENV_BINARY, str(tmp_path / "missing"))
    with pytest.raises(runner.SitlNotFound, match="Setting up SITL on Linux"):
        runner.find_binary()
    exe = tmp_path / "arducopter"
    exe.write_text("#!/bin/sh\n")
    with pytest.raises(runner.SitlNotFound, match="not executable"):
        runner.find_binary(exe)
    exe.chmod(0o755)
    assert runner.find_binary(exe) == exe
    monkeypatch.setenv(runner.ENV_BINARY, str(exe))
    assert runner.find_binary() == exe
    assert issubclass(runner.SitlNotFound, UserError)


def test_sitl_command_line_and_parameters(tmp_path):
    p = runner.SitlProcess(tmp_path / "arducopter", instance=3, workdir=tmp_path / "w")
    cmd = p.command()
    assert cmd[cmd.index("-I") + 1] == "3" and "--speedup" in cmd and cmd[cmd.index("--speedup") + 1] == "1"
    assert p.port("pilot") == 5790 and p.port("camera") == 5792 and p.port("bridge") == 5793
    assert p.parameters["GPS1_TYPE"] == 0 and p.parameters["PLND_TYPE"] == 1
    assert all(p.parameters[f"EK3_SRC1_{k}"] == 6 for k in ("POSXY", "VELXY", "POSZ", "VELZ", "YAW"))
    v = runner.SitlProcess(tmp_path / "arducopter", instance=3, workdir=tmp_path / "v", vicon=True)
    assert "--serial5=sim:vicon:" in v.command() and v.parameters["SERIAL5_PROTOCOL"] == 2
    assert os.path.basename(cmd[0]) == "arducopter"


def test_listening_ports_sees_a_listener():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        assert s.getsockname()[1] in runner.listening_tcp_ports()
