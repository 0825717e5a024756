"""The bridge's attitude (ATTITUDE_QUATERNION -> Imu, TIMESYNC) and LANDING_TARGET cores, against
references computed here another way (Euler matrices written out, OpenCV's projection, ArduPilot's
line-of-sight formula)."""

from __future__ import annotations

import math
import random

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from rpa_mavlink_bridge.attitude import AttitudeStream, TimeSync, imu_covariances, imu_from_attitude
from rpa_mavlink_bridge.landing import LandingTargetConfig, LandingTargetSender, landing_target


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _matrix_xyzw(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _wxyz_of_matrix(R):
    """Shepperd-free (fine away from a half turn, as the angles below are): w from the trace."""
    w = math.sqrt(max(0.0, 1 + np.trace(R))) / 2
    return (w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w))


@pytest.mark.parametrize("roll_deg, pitch_deg, yaw_deg", [(0, 0, 0), (0, 0, 90), (10, 0, 0), (0, 15, 0),
                                                          (5, -8, 37), (-20, 12, -150), (3, 2, 179)])
def test_attitude_ned_frd_to_enu_flu_by_the_euler_identities(roll_deg, pitch_deg, yaw_deg):
    """NED/FRD (roll, pitch, yaw) is ENU/FLU (roll, -pitch, 90 deg - yaw): right wing down is left wing up
    about the same forward axis, nose up is a negative rotation about FLU's left axis, and the heading is
    measured from north clockwise in NED but from east anticlockwise in ENU. Rates: (p, -q, -r)."""
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    R_ned = _rz(y) @ _ry(p) @ _rx(r)
    q, w = imu_from_attitude(_wxyz_of_matrix(R_ned), (0.1, 0.2, 0.3))
    expected = _rz(math.pi / 2 - y) @ _ry(-p) @ _rx(r)
    np.testing.assert_allclose(_matrix_xyzw(q), expected, atol=1e-9)
    np.testing.assert_allclose(w, (0.1, -0.2, -0.3))
    level_east = imu_from_attitude((math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)), (0, 0, 0))[0]
    np.testing.assert_allclose(level_east, (0, 0, 0, 1), atol=1e-12)  # nose east: ENU yaw 0


def test_attitude_refuses_a_zero_or_non_finite_quaternion_and_covariances_follow_the_parameters():
    for q in ((0, 0, 0, 0), (math.nan, 0, 0, 1)):
        with pytest.raises(ValueError):
            imu_from_attitude(q, (0, 0, 0))
    o, g, a = imu_covariances(0.5, 2.0)
    assert o[0] == o[4] == o[8] == pytest.approx(math.radians(0.5) ** 2) and o[1] == 0
    assert g[4] == pytest.approx(math.radians(2.0) ** 2)
    assert a[0] == -1.0  # sensor_msgs/Imu: linear acceleration not provided


def test_timesync_min_rtt_window_recovers_the_offset_under_asymmetric_delays():
    rng = random.Random(5)
    offset = 123_456_789_000  # autopilot boot time minus ROS time, ns
    ts = TimeSync(window=16)
    worst_asym = []
    for k in range(40):
        t_send = 10**12 + k * 10**9
        up, down = rng.uniform(1e6, 30e6), rng.uniform(1e6, 30e6)  # each leg 1-30 ms, independent
        if k % 7 == 3:
            down += 200e6  # a delayed answer
        tc1 = t_send + up + offset
        t_recv = round(t_send + up + down)
        assert ts.on_answer(t_send, round(tc1), t_recv)
        worst_asym.append(abs(up - down) / 2)
    best = ts.best
    err = best.offset_ns - offset
    assert abs(err) <= max(worst_asym) and best.rtt_ns < 62e6 and abs(err) < best.rtt_ns / 2 + 1
    # a sample's stamp: boot time minus the offset
    stamp, src = ts.stamp_ns(5000, 5000 * 10**6 - offset + 3_000_000)  # arriving 3 ms after it was taken
    assert src == "timesync" and abs(stamp - (5000 * 10**6 - offset)) == pytest.approx(abs(err), abs=1)
    # refused: absurd round trips (more than a clock step negative, or over a second)
    assert not ts.on_answer(2 * 10**8, 5, 5) and not ts.on_answer(0, 5, 2 * 10**9)
    # a reboot: the offset jumps by far more than the round trip -> the window restarts
    assert ts.on_answer(10**13, 1_000_000, 10**13 + 2_000_000)
    assert ts.resets == 1 and abs(ts.best.offset_ns - (1_000_000 - 10**13 - 1_000_000)) < 1


def test_timesync_on_a_stepped_clock_keeps_slightly_negative_round_trips():
    """Simulated time advances in steps (one per frame): the answer can be read back before the clock
    has moved, the arrival then computed a little before the send. The offset is still right."""
    boot = 5 * 10**12
    ts = TimeSync()
    t = 10**13
    assert ts.on_answer(t, t - boot, t - 2_000_000)  # read back 2 ms (wall) later, the clock unmoved
    assert abs(ts.best.offset_ns - (-boot)) <= 1_000_000 and ts.best.rtt_ns == 2_000_000


def test_timesync_unwraps_time_boot_ms_and_refuses_a_mapping_that_no_longer_fits():
    ms32 = (1 << 32) * 10**6  # time_boot_ms wraps after 2^32 ms
    boot0 = 10**12
    ts = TimeSync()
    t = boot0 + ms32 - 5 * 10**9  # 5 s before the wrap, in the autopilot's clock: boot0 + that
    assert ts.on_answer(t, t - boot0, t)
    after = t + 10 * 10**9  # 10 s later: time_boot_ms has wrapped to 5 s
    wrapped_ms = ((after - boot0) // 10**6) % (1 << 32)
    assert ts.stamp_ns(wrapped_ms, after + 2_000_000) == (after, "timesync")
    # the autopilot rebooted since the last answer: boot time 3 s maps 49 days back -> arrival, counted
    assert ts.stamp_ns(3000, after) == (after - ts.link_delay_ns, "stale") and ts.implausible == 1


def test_timesync_fallback_is_arrival_minus_the_configured_link_delay():
    ts = TimeSync(link_delay_s=0.004)
    assert ts.stamp_ns(123, 10**9) == (10**9 - 4_000_000, "arrival") and ts.source == "arrival"


def test_attitude_stream_rerequests_only_when_stalled_and_not_faster_than_the_stall_period():
    a = AttitudeStream(50.0, stall_s=1.0)
    assert a.request_due(0.0, new_autopilot=True)
    a.requested(0.0)
    a.received(0.5)
    assert not a.request_due(1.2, False)
    assert a.request_due(1.6, False)  # nothing for 1.1 s
    a.requested(1.6)
    assert not a.request_due(2.0, False) and a.request_due(2.7, False)
    assert not AttitudeStream(0.0).request_due(5.0, True)


# ----------------------------------------------------------------- LANDING_TARGET
K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
AIM = (0.16, 0.10, 0.0)  # the centre of a 9 x 6 board of 40 mm squares, in its target frame


def _target_pose(rng):
    R = cv2.Rodrigues(np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3)]))[0]
    t = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(0.3, 4.0)])
    return R, t


def _xyzw(R):
    w, x, y, z = _wxyz_of_matrix(R)
    return (x, y, z, w)


def test_landing_target_angles_match_the_pixel_of_the_aim_point_through_opencv():
    """angle_x / angle_y are the aim point's angular offsets from the image centre: atan of its
    normalised image coordinates ((u - cx) / fx), taken here from cv2.projectPoints."""
    rng = random.Random(2)
    cfg = LandingTargetConfig(aim_m=AIM, size_m=(0.42, 0.30))
    for _ in range(20):
        R, t = _target_pose(rng)
        lt = landing_target(10**18, tuple(t), _xyzw(R), cfg)
        (u, v), = cv2.projectPoints(np.array([AIM]), cv2.Rodrigues(R)[0], t, K, None)[0][:, 0]
        assert lt.angle_x == pytest.approx(math.atan((u - 640) / 900.0), abs=1e-9)
        assert lt.angle_y == pytest.approx(math.atan((v - 360) / 900.0), abs=1e-9)
        p = R @ np.array(AIM) + t
        assert lt.distance == pytest.approx(float(np.linalg.norm(p)))
        assert lt.size_x == pytest.approx(2 * math.atan(0.21 / lt.distance))
        # downward camera, image top forward: body FRD = (-y_c, x_c, z_c); ArduPilot's line of sight
        # from the angles, (-tan(angle_y), tan(angle_x), 1) normalised, is the position form's direction
        assert (lt.x, lt.y, lt.z) == pytest.approx((-p[1], p[0], p[2]), abs=1e-9)
        los = np.array([-math.tan(lt.angle_y), math.tan(lt.angle_x), 1.0])
        np.testing.assert_allclose(np.array([lt.x, lt.y, lt.z]) / lt.distance, los / np.linalg.norm(los), atol=1e-9)
        assert (lt.position_valid, lt.frame, lt.time_usec) == (1, mavlink2.MAV_FRAME_BODY_FRD, 10**15)


def test_landing_target_position_form_follows_a_forward_camera_mounting():
    """A camera looking forward (optical z = body x, image right = body right, image down = body down)."""
    cfg = LandingTargetConfig(camera_rpy_deg=(-90.0, 0.0, -90.0))
    lt = landing_target(1000, (0.3, -0.2, 2.0), (0, 0, 0, 1), cfg)
    assert (lt.x, lt.y, lt.z) == pytest.approx((2.0, 0.3, -0.2))
    # the target frame (identity in the camera) seen in FRD: its axes are the optical ones
    w, x, y, z = lt.q_wxyz
    R = _matrix_xyzw((x, y, z, w))
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-9)


def test_landing_target_sender_staleness_order_and_geometry_drops_are_counted():
    s = LandingTargetSender(LandingTargetConfig(max_age_s=0.2, target_num=3))
    now = 10**12
    q = (0, 0, 0, 1)
    # aiming at the pad's centre (the default), nothing goes out until /tf_static said where it is
    assert s.process(now - 2 * 10**8, (0.0, 0.0, 1.0), q, now) == (None, "no_aim")
    assert s.set_centre(np.eye(3), np.zeros(3)) and not s.set_centre(np.eye(3), np.zeros(3))
    lt, why = s.process(now - 10**8, (0.0, 0.0, 1.0), q, now)
    assert lt is not None and why == "" and lt.target_num == 3
    assert s.process(now - 3 * 10**8, (0, 0, 1.0), q, now) == (None, "stale")
    assert s.process(now - 10**8, (0, 0, 1.0), q, now) == (None, "out_of_order")
    assert s.process(now + 10**9, (0, 0, 1.0), q, now) == (None, "future_stamp")
    assert s.process(now, (0, 0, -1.0), q, now) == (None, "behind_camera")
    assert s.process(now, (0, 0, 1.0), (0, 0, 0, 0), now) == (None, "bad_pose")
    assert s.process(now, (0, 0, 1.0), q, now, link_ready=False) == (None, "link_down")
    assert s.process(now, (0, 0, 1.0), q, now)[0] is not None
    c = s.counters
    assert (c["landing_target_sent"], c["landing_target_dropped_stale"], c["landing_target_received"]) == (2, 1, 9)
    assert c["landing_target_dropped_no_aim"] == 1


def test_the_aim_defaults_to_the_board_frames_origin_and_a_given_aim_wins():
    """vps_node's board frame is the pad's centre, z out of the face: T_target_in_board = (diag(1, -1, -1),
    -diag(1, -1, -1) c) for a centre c in the target frame (rpa_vps.vps.frames.target_in_board)."""
    c = np.array([0.084, 0.056, 0.0])  # a 7 x 5 chessboard of 28 mm: ((7-1) 0.028 / 2, (5-1) 0.028 / 2, 0)
    flip = np.diag([1.0, -1.0, -1.0])
    s = LandingTargetSender(LandingTargetConfig())
    assert s.set_centre(flip, -flip @ c)
    np.testing.assert_allclose(s.aim_m, c, atol=1e-12)
    fixed = LandingTargetSender(LandingTargetConfig(aim_m=(0.1, 0.2, 0.0)))
    assert not fixed.set_centre(flip, -flip @ c)
    np.testing.assert_allclose(fixed.aim_m, (0.1, 0.2, 0.0))
