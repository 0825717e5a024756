"""sim_autopilot, the ArduCopter stand-in of the simulated flight."""


def test_sim_autopilot_running_stats_equal_the_batch_summary():
    """The stand-in accumulates its summary per message (constant memory over a long soak); it must
    say exactly what the batch summary of every stored message says."""
    import math
    import random
    from types import SimpleNamespace

    from rpa_sim.autopilot.sim_autopilot import VpeStats, summarize

    rng = random.Random(3)
    t, rc, msgs = 0.0, 0, []
    for i in range(500):
        t += 0.4 if i % 97 == 96 else rng.choice([0.033, 0.034, 0.05])
        rc = (rc + (1 if i % 150 == 149 else 0)) % 256
        cov = [math.nan] * 21 if i == 7 else ([0.0] * 21 if i == 9 else [0.01] * 21)
        msgs.append((t, SimpleNamespace(x=rng.random(), y=rng.random(), z=-rng.random(), yaw=rng.random(),
                                        reset_counter=rc, covariance=cov)))
    stats = VpeStats()
    for tm, m in msgs:
        stats.add(tm, m)
    assert stats.summary() == summarize(msgs)
    assert stats.summary()["gaps_over_300ms"] >= 5 and stats.summary()["resets"] == 3
    assert VpeStats().summary() == summarize([]) == {"vision_position_estimates": 0}


def _target_in_cam_for(base_enu_yaw: float, height: float = 2.0):
    """``T_target_in_cam`` of a level vehicle at ENU yaw ``base_enu_yaw`` above the board's origin, downward
    camera (vps_node's defaults: board = map, camera optical frame in base_link = Rz(-90) Rx(180))."""
    import numpy as np

    c, s = np.cos(base_enu_yaw), np.sin(base_enu_yaw)
    R_base_in_map = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R_cam_in_base = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1.0]])  # image right = right, down = back
    R_target_in_map = np.diag([1.0, -1.0, -1.0])
    R_cam_in_map = R_base_in_map @ R_cam_in_base
    R_target_in_cam = R_cam_in_map.T @ R_target_in_map
    t = R_cam_in_map.T @ (np.zeros(3) - np.array([0.0, 0.0, height]))
    return R_target_in_cam, t


def test_ground_truth_attitude_of_a_level_vehicle_is_its_heading_in_ned_and_interpolates():
    """ENU yaw 0 (nose east) is NED yaw 90 deg: q = (cos 45, 0, 0, sin 45); halfway between two frames
    turning from ENU 0 to -20 deg (NED 90 -> 110 deg) it is NED 100 deg, turning at 20 deg/s (FRD +r)."""
    import math

    import pytest

    from rpa_sim.autopilot.sim_autopilot import GroundTruth

    g = GroundTruth()
    assert g.attitude(5) is None
    g.add_frame(0, *_target_in_cam_for(0.0))
    g.add_frame(10**9, *_target_in_cam_for(math.radians(-20.0)))
    q, rates = g.attitude(1)  # just after the first frame (at it, nothing brackets it yet)
    assert q == pytest.approx((math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)), abs=1e-6)
    q, rates = g.attitude(5 * 10**8)
    assert q == pytest.approx((math.cos(math.radians(50)), 0, 0, math.sin(math.radians(50))), abs=1e-6)
    assert rates == pytest.approx((0, 0, math.radians(20.0)), abs=1e-6)
    assert g.attitude(2 * 10**9) is None  # not known yet


def test_ground_truth_judges_a_landing_target_against_the_true_direction():
    import math
    from types import SimpleNamespace

    import pytest

    from rpa_sim.autopilot.sim_autopilot import GroundTruth

    g = GroundTruth(aim_m=(0.0, 0.0, 0.0))
    R, t = _target_in_cam_for(0.3, height=1.5)  # the aim point (board origin) straight below: t = (0, 0, 1.5)
    g.add_frame(10**15, R, t)
    ax = math.atan2(t[0], t[2])
    g.judge_landing_target(SimpleNamespace(time_usec=10**12, angle_x=ax + math.radians(1.0), angle_y=0.0,
                                           x=0.01, y=0.0, z=1.5, distance=1.5))
    assert g.angle_errors_deg == [pytest.approx(1.0, abs=1e-6)]
    s = g.landing_summary()
    assert s["landing_targets"] == 1 and s["last_target"]["offset_error_m"] == pytest.approx(0.01, abs=1e-9)
    # the pad straight below the camera at the last frame, 1.5 m down: no offset
    end = s["trajectory_end"]  # where the scripted trajectory ended (not a measured touchdown)
    assert end["height_m"] == pytest.approx(1.5) and end["offset_norm_m"] == pytest.approx(0)
