"""Trajectories: waypoint interpolation (hand values), clamping and looping, the canned ones."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from rpa_common.errors import GeometryError
from rpa_common.geometry import Pose

from rpa_camera.target import ChessboardTarget
from rpa_sim.errors import SimError
from rpa_sim.render import (
    FunctionTrajectory,
    StaticTrajectory,
    Waypoint,
    WaypointTrajectory,
    approach,
    as_trajectory,
    circle,
    fast,
    fronto_distance_m,
    hover,
    landing,
)

BOARD = ChessboardTarget(7, 5, 0.05, 0.02)
QZ90 = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))  # 90 deg about z


def angle_about_z(p: Pose) -> float:
    return math.degrees(math.atan2(p.R[1, 0], p.R[0, 0]))


def test_waypoints_linear_position_and_slerp_orientation():
    traj = WaypointTrajectory([Waypoint(0.0, (0, 0, 0)), Waypoint(2.0, (2, 4, -6), QZ90),
                               Waypoint(3.0, (2, 4, -7), QZ90)])
    p = traj.pose(0.5)
    np.testing.assert_allclose(p.t, [0.5, 1.0, -1.5])
    assert angle_about_z(p) == pytest.approx(22.5)
    p = traj.pose(2.5)
    np.testing.assert_allclose(p.t, [2, 4, -6.5])
    assert angle_about_z(p) == pytest.approx(90.0)
    assert traj.duration_s == 3.0
    # exactly at the waypoints
    np.testing.assert_allclose(traj.pose(2.0).t, [2, 4, -6])


def test_waypoints_hold_outside_and_loop():
    wps = [Waypoint(1.0, (0, 0, 0)), Waypoint(3.0, (2, 0, 0))]
    held = WaypointTrajectory(wps)
    np.testing.assert_allclose(held.pose(-5.0).t, [0, 0, 0])
    np.testing.assert_allclose(held.pose(10.0).t, [2, 0, 0])
    looped = WaypointTrajectory(wps, loop=True)
    np.testing.assert_allclose(looped.pose(1.5 + 2.0 * 3).t, [0.5, 0, 0])
    np.testing.assert_allclose(looped.pose(0.5).t, [1.5, 0, 0])  # 0.5 == 2.5 modulo the 2 s span


def test_orientation_is_normalised():
    traj = WaypointTrajectory([Waypoint(0.0, (0, 0, 0), (0, 0, 2.0, 2.0))])
    assert angle_about_z(traj.pose(0.0)) == pytest.approx(90.0)


@pytest.mark.parametrize("wps", [[], [Waypoint(1.0, (0, 0, 0)), Waypoint(1.0, (1, 0, 0))],
                                 [Waypoint(2.0, (0, 0, 0)), Waypoint(1.0, (1, 0, 0))],
                                 [Waypoint(0.0, (0, 0, 0), (0, 0, 0, 0))], [(0.0, (0, 0, 0))],
                                 [Waypoint(float("nan"), (0, 0, 0))]])
def test_bad_waypoints_raise(wps):
    with pytest.raises((SimError, GeometryError)):  # a zero quaternion is refused by the geometry itself
        WaypointTrajectory(wps)


def test_function_and_static_trajectories():
    f = FunctionTrajectory(lambda t: Pose(t=[t, 0, 0]))
    np.testing.assert_allclose(f.pose(2.0).t, [2, 0, 0])
    assert isinstance(as_trajectory(Pose.identity()), StaticTrajectory)
    g = as_trajectory(lambda t: Pose(t=[0, t, 0]))
    np.testing.assert_allclose(g.pose(3.0).t, [0, 3, 0])
    with pytest.raises(SimError):
        FunctionTrajectory(lambda t: np.eye(4)).pose(0.0)
    with pytest.raises(SimError):
        as_trajectory("circle")


def test_hover_stays_near_its_station_looking_at_the_board():
    traj = hover(BOARD, 0.8, wobble_m=0.01, wobble_deg=1.0)
    ts = np.linspace(0, 10, 41)
    for t in ts:
        p = traj.pose(t)
        assert np.linalg.norm(p.t - (BOARD.center + np.array([0, 0, -0.8]))) <= 0.01 * math.sqrt(1 + 1 + 0.25) + 1e-12
        assert math.degrees(p.rotation_angle_to(Pose.identity())) <= math.sqrt(3) * 1.0 + 1e-9
    assert len({tuple(np.round(traj.pose(t).t, 9)) for t in ts}) > 30  # it does move
    still = hover(BOARD, 0.8, wobble_m=0.0, wobble_deg=0.0).pose(3.3)
    np.testing.assert_allclose(still.t, BOARD.center + np.array([0, 0, -0.8]))


def test_approach_along_the_optical_axis():
    traj = approach(BOARD, 2.0, 0.5, 3.0)
    for t, d in ((0.0, 2.0), (1.0, 1.5), (3.0, 0.5), (5.0, 0.5)):
        p = traj.pose(t)
        np.testing.assert_allclose(p.t, BOARD.center + np.array([0, 0, -d]), atol=1e-12)
        np.testing.assert_allclose(p.R, np.eye(3), atol=1e-12)


def test_circle_radius_and_look_at():
    traj = circle(BOARD, 0.2, 0.6, 4.0)
    for t in np.linspace(0, 4, 9):
        p = traj.pose(t)
        rel = p.t - BOARD.center
        assert math.hypot(rel[0], rel[1]) == pytest.approx(0.2)
        assert rel[2] == pytest.approx(-0.6)
        c = p.inverse().apply(BOARD.center)  # the board centre on the optical axis
        assert abs(c[0]) < 1e-12 and abs(c[1]) < 1e-12 and c[2] > 0
    np.testing.assert_allclose(traj.pose(1.0).t - BOARD.center, [0, 0.2, -0.6], atol=1e-12)
    # image up is the board's -y: the board's +y axis points down the image
    R = traj.pose(0.0).inverse().R
    assert (R @ [0, 1, 0])[1] > 0.9


def test_fronto_distance_hand_value():
    # 0.39 m wide board over half of a 90 deg field: d = 0.39 / (0.5 * 2 * tan 45)
    assert fronto_distance_m(BOARD, 90.0, 0.5) == pytest.approx(BOARD.size_m[0] / 1.0)
    with pytest.raises(SimError):
        fronto_distance_m(BOARD, 90.0, 0.0)


@pytest.mark.parametrize("fn, args", [(hover, (0.0,)), (approach, (1.0, -1.0, 2.0)), (circle, (0.1, 0.5, 0.0))])
def test_bad_canned_parameters_raise(fn, args):
    with pytest.raises(SimError):
        fn(BOARD, *args)


def test_waypoint_pose_matches_rodrigues():
    q = Pose(cv2.Rodrigues(np.array([0.1, 0.2, 0.3]))[0]).to_quaternion()
    p = Waypoint(0.0, (1, 2, 3), q).as_pose()
    np.testing.assert_allclose(p.rvec, [0.1, 0.2, 0.3], atol=1e-12)


def _speeds(traj, t0: float, t1: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, finite-difference velocities (m/s) and rotation rates (deg/s) along ``traj``."""
    ts = np.arange(t0, t1, dt)
    poses = [traj.pose(float(t)) for t in ts]
    pos = np.array([p.t for p in poses])
    rates = np.array([math.degrees(a.rotation_angle_to(b)) / dt for a, b in itertools.pairwise(poses)])
    return ts, np.diff(pos, axis=0) / dt, rates


def test_landing_descends_from_its_start_to_its_end_height_and_holds():
    traj = landing(BOARD, 4.0, 0.15, 20.0, offset_m=(0.35, -0.25), sway_m=0.12, yaw_deg=60.0, yaw_sway_deg=4.0)
    height = lambda t: -(traj.pose(t).t[2] - BOARD.center[2])  # noqa: E731 - above the pad
    assert height(0.0) == pytest.approx(4.0, abs=1e-12)
    assert height(20.0) == pytest.approx(0.15, abs=1e-12)
    assert height(25.0) == pytest.approx(0.15, abs=1e-12) and height(-1.0) == pytest.approx(4.0, abs=1e-12)
    assert height(10.0) == pytest.approx((4.0 + 0.15) / 2, abs=1e-12)  # the ease is symmetric
    np.testing.assert_allclose(traj.pose(25.0).t, traj.pose(20.0).t, atol=1e-12)  # landed: held
    # lateral: starts at the offset (+- the sway), ends on the pad's centre (+- the sway scaled by height)
    start, end = traj.pose(0.0).t - BOARD.center, traj.pose(20.0).t - BOARD.center
    assert np.linalg.norm(start[:2] - [0.35, -0.25]) <= 0.12 * math.sqrt(2)
    assert np.linalg.norm(end[:2]) <= 0.12 * 0.15 / 4.0 * math.sqrt(2) + 1e-12
    # yaw (about the optical axis, the pad's normal) turns 60 deg over the descent, +- the wobble
    yaw = lambda t: math.degrees(math.atan2(traj.pose(t).R[1, 0], traj.pose(t).R[0, 0]))  # noqa: E731
    assert yaw(20.0) - yaw(0.0) == pytest.approx(60.0, abs=2 * 4.0 + 2 * 3.0)


def test_landing_is_continuous_monotone_and_keeps_the_pad_in_view():
    traj = landing(BOARD, 4.0, 0.15, 20.0)
    ts, v, rates = _speeds(traj, 0.0, 20.0)
    # a cosine ease: peak descent rate pi/2 * 3.85 m / 20 s; never climbs
    assert v[:, 2].max() == pytest.approx(math.pi / 2 * 3.85 / 20.0, rel=0.02)
    assert v[:, 2].min() >= 0.0  # z grows towards the pad: the camera only descends
    assert np.abs(v[:, :2]).max() < 0.6 and rates.max() < 30.0  # smooth, no jump anywhere
    assert len({round(float(r), 6) for r in rates}) > 100  # it does sway and turn
    # the pad's centre stays inside a 70 deg 16:9 camera's view all the way down
    tx, ty = math.tan(math.radians(35.0)), math.tan(math.radians(35.0)) * 9 / 16
    for t in ts[::100]:
        c = traj.pose(float(t)).inverse().apply(BOARD.center)
        assert c[2] > 0 and abs(c[0] / c[2]) < tx and abs(c[1] / c[2]) < ty, t


def test_fast_sweeps_and_yaws_at_its_rates_with_the_board_on_axis():
    traj = fast(BOARD, 1.0, sweep_m=0.3, period_s=2.0, yaw_deg=45.0)
    ts, v, rates = _speeds(traj, 0.0, 4.0)
    assert np.abs(v[:, 0]).max() == pytest.approx(0.3 * math.pi, rel=0.01)  # x sweep: A w
    assert np.abs(v[:, 1]).max() == pytest.approx(0.15 * 1.7 * math.pi, rel=0.01)
    assert rates.max() >= 45.0 * 1.3 * math.pi * 0.95  # the yaw's peak rate alone is 184 deg/s
    for t in ts[::50]:
        p = traj.pose(float(t))
        d = -(p.t[2] - BOARD.center[2])
        assert 0.9 - 1e-9 <= d <= 1.1 + 1e-9
        c = p.inverse().apply(BOARD.center)  # yaw turns about the optical axis: the centre stays on it
        assert abs(c[0]) < 1e-9 and abs(c[1]) < 1e-9 and c[2] > 0
    np.testing.assert_allclose(traj.pose(0.3).t, traj.pose(0.3).t)  # pure function of t


@pytest.mark.parametrize("kw", [{"start_height_m": 0.1, "end_height_m": 0.15}, {"duration_s": 0.0},
                                {"end_height_m": -1.0}])
def test_bad_landing_parameters_raise(kw):
    with pytest.raises(SimError):
        landing(BOARD, **kw)


@pytest.mark.parametrize("name", ["landing", "fast"])
def test_named_trajectories_are_selectable_in_the_sim_source(name):
    from rpa_camera.camera_sources.base import OutputFormat
    from rpa_sim.camera_source import TRAJECTORIES, SimSource

    assert name in TRAJECTORIES
    src = SimSource(10.0, OutputFormat(160, 90), trajectory=name, period_s=8.0, supersampling=1)
    traj = src.sim.trajectory
    board = src.sim.target
    if name == "landing":  # 4 m down to 0.15 m above the pad over period_s
        assert -(traj.pose(0.0).t[2] - board.center[2]) == pytest.approx(4.0)
        assert -(traj.pose(8.0).t[2] - board.center[2]) == pytest.approx(0.15)
    else:
        assert traj.pose(0.5).rotation_angle_to(traj.pose(0.6)) > 0.05
