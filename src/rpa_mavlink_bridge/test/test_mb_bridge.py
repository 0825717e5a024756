"""VisionBridge decisions with simulated clocks: rate cap, staleness, reset counter, covariance, speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_mavlink_bridge.bridge import (
    BridgeConfig,
    DropReason,
    Origin,
    OriginAnnouncer,
    PoseSample,
    RateCap,
    VisionBridge,
)

S = 1_000_000_000  # ns per second
T0 = 1_700_000_000 * S
LEVEL_EAST = (0.0, 0.0, 0.0, 1.0)


def pose(stamp_ns: int, position=(1.0, 2.0, 3.0), orientation=LEVEL_EAST, covariance=None, frame="map"):
    return PoseSample(stamp_ns, frame, position, orientation, covariance)


def run_stream(bridge: VisionBridge, rate_hz: float, duration_s: float, latency_s: float = 0.005):
    """Feed poses at ``rate_hz``; each arrives ``latency_s`` after its stamp. Returns the sent times."""
    sent = []
    for i in range(int(duration_s * rate_hz)):
        t = i / rate_hz
        d = bridge.process(pose(T0 + round(t * S)), T0 + round((t + latency_s) * S), 100.0 + t + latency_s)
        if d.position is not None:
            sent.append(t)
    return sent


def test_rate_cap_holds_30_hz_from_100_hz_input():
    b = VisionBridge(BridgeConfig(rate_cap_hz=30.0))
    sent = run_stream(b, 100.0, 10.0)
    assert len(sent) == pytest.approx(300, abs=2)          # 30 Hz, not the 25 Hz of a naive min-interval
    gaps = np.diff(sent)
    assert gaps.min() >= 0.5 / 30 - 1e-9                    # never two sends within half a period
    for start in np.arange(0.0, 9.0, 0.1):                  # no 1 s window over the cap
        assert sum(start <= t < start + 1.0 for t in sent) <= 31
    assert b.counters["dropped_rate_cap"] == 1000 - len(sent)
    assert set(k for k in b.counters if k.startswith("dropped_")) == {"dropped_rate_cap"}


def test_input_below_the_cap_passes_untouched():
    b = VisionBridge(BridgeConfig(rate_cap_hz=30.0))
    assert len(run_stream(b, 20.0, 5.0)) == 100


def test_rate_cap_token_bucket_by_hand():
    cap = RateCap(10.0)  # one token per 0.1 s, at most 1.5 stored
    assert cap.allow(0.0)
    assert not cap.allow(0.04)
    assert cap.allow(0.10)
    assert not cap.allow(0.11)


def test_stale_and_future_poses_are_dropped_never_sent():
    b = VisionBridge(BridgeConfig(pose_timeout_s=0.3))
    now = T0 + 10 * S
    assert b.process(pose(now - int(0.31 * S)), now, 1.0).dropped == DropReason.STALE
    assert b.process(pose(now + int(0.31 * S)), now, 1.1).dropped == DropReason.FUTURE_STAMP
    assert b.process(pose(now - int(0.29 * S)), now, 1.2).position is not None
    assert b.counters["dropped_stale"] == 1 and b.counters["dropped_future_stamp"] == 1


def test_a_pose_is_never_sent_twice_nor_out_of_order():
    b = VisionBridge()
    assert b.process(pose(T0), T0, 1.0).position is not None
    assert b.process(pose(T0), T0 + S // 100, 2.0).dropped == DropReason.OUT_OF_ORDER
    assert b.process(pose(T0 - S // 100), T0 + S // 100, 3.0).dropped == DropReason.OUT_OF_ORDER
    assert b.counters["sent"] == 1


@pytest.mark.parametrize(("position", "orientation", "reason"), [
    ((math.nan, 0.0, 0.0), LEVEL_EAST, DropReason.NOT_FINITE),
    ((0.0, math.inf, 0.0), LEVEL_EAST, DropReason.NOT_FINITE),
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0), DropReason.NOT_FINITE),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), DropReason.BAD_ORIENTATION),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.5), DropReason.BAD_ORIENTATION),
])
def test_invalid_poses_are_dropped_and_counted(position, orientation, reason):
    b = VisionBridge()
    d = b.process(pose(T0, position, orientation), T0, 1.0)
    assert d.dropped == reason and d.position is None
    assert b.counters[f"dropped_{reason}"] == 1
    assert b.process(pose(T0 + 1), T0 + 1, 2.0).position is not None  # and the bridge carries on


def test_frame_stamp_and_link_checks():
    b = VisionBridge()
    assert b.process(pose(T0, frame="odom"), T0, 1.0).dropped == DropReason.WRONG_FRAME
    assert b.process(pose(0), T0, 1.0).dropped == DropReason.NO_STAMP
    assert b.process(pose(T0), T0, 1.0, link_ready=False).dropped == DropReason.LINK_DOWN
    any_frame = VisionBridge(BridgeConfig(expected_frame_id="", require_autopilot=False))
    assert any_frame.process(pose(T0, frame="odom"), T0, 1.0, link_ready=False).position is not None


def test_enu_pose_becomes_ned_fields_with_usec_from_stamp():
    b = VisionBridge()
    stamp = 1234 * S + 567_891_234
    vp = b.process(pose(stamp), stamp, 1.0).position
    assert vp.usec == 1_234_567_891
    assert (vp.x, vp.y, vp.z) == (2.0, 1.0, -3.0)
    assert math.degrees(vp.yaw) == pytest.approx(90.0)
    assert (vp.roll, vp.pitch) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_pose_without_covariance_gets_the_configured_noise_never_zeros():
    cfg = BridgeConfig(position_noise_m=0.1, roll_pitch_noise_rad=0.02, yaw_noise_rad=0.05)
    d = VisionBridge(cfg).process(pose(T0), T0, 1.0)
    c = d.position.covariance
    assert d.covariance_from == "configured"
    assert [c[i] for i in (0, 6, 11)] == pytest.approx([0.01] * 3)
    assert [c[i] for i in (15, 18, 20)] == pytest.approx([0.0004, 0.0004, 0.0025])
    assert sum(abs(v) for i, v in enumerate(c) if i not in (0, 6, 11, 15, 18, 20)) == 0.0


@pytest.mark.parametrize("bad", [
    [0.0] * 36,                                                 # all zeros: claims certainty
    list(np.diag([0.01, 0.01, 0.0, 0.01, 0.01, 0.01]).ravel()),  # one zero variance
    list(np.diag([0.01, -1.0, 0.01, 0.01, 0.01, 0.01]).ravel()),  # negative
    [math.nan] + [0.0] * 35,
])
def test_unusable_message_covariance_falls_back_to_configured(bad):
    b = VisionBridge(BridgeConfig(position_noise_m=0.2))
    d = b.process(pose(T0, covariance=tuple(bad)), T0, 1.0)
    assert d.covariance_from == "configured"
    assert d.position.covariance[0] == pytest.approx(0.04)
    assert b.counters["covariance_fallback"] == 1


def test_message_covariance_is_rotated_into_ned():
    cov = np.diag([1.0, 4.0, 9.0, 0.01, 0.02, 0.03])
    d = VisionBridge().process(pose(T0, orientation=(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)),
                                    covariance=tuple(cov.ravel())), T0, 1.0)
    c = d.position.covariance
    assert d.covariance_from == "message"
    # nose north: x/y swap, rotation about east becomes pitch, about north becomes roll
    assert [c[i] for i in (0, 6, 11, 15, 18, 20)] == pytest.approx([4.0, 1.0, 9.0, 0.02, 0.01, 0.03])


def test_unknown_covariance_is_nan_in_the_first_element():
    c = VisionBridge(BridgeConfig(covariance_source="unknown")).process(pose(T0), T0, 1.0).position.covariance
    assert math.isnan(c[0]) and len(c) == 21


def test_reset_counter_follows_vps_status_by_stamp_else_latest():
    b = VisionBridge()
    assert b.process(pose(T0), T0, 1.0).position.reset_counter == 0
    assert not b.reset.seen
    b.on_status(T0 + S, 4)
    b.on_status(T0 + 2 * S, 5)
    assert b.process(pose(T0 + S), T0 + S, 2.0).position.reset_counter == 4        # its own frame's status
    assert b.process(pose(T0 + 3 * S), T0 + 3 * S, 3.0).position.reset_counter == 5  # no status yet: latest
    b.on_status(T0 + 4 * S, 256 + 6)
    assert b.reset.latest == 6  # uint8 wrap, as MAVLink's


def test_speed_from_successive_poses():
    cfg = BridgeConfig(send_speed=True, position_noise_m=0.1, rate_cap_hz=100.0)
    b = VisionBridge(cfg)
    assert b.process(pose(T0, (0.0, 0.0, 0.0)), T0, 1.0).speed is None          # nothing to difference yet
    d = b.process(pose(T0 + S // 10, (1.0, 0.5, -0.2)), T0 + S // 10, 1.1)      # 0.1 s later
    assert (d.speed.x, d.speed.y, d.speed.z) == pytest.approx((5.0, 10.0, 2.0))  # NED m/s
    assert d.speed.covariance[0] == pytest.approx(2 * 0.01 / 0.01)               # (P1 + P2) / dt^2
    assert d.speed.usec == (T0 + S // 10) // 1000
    b.on_status(T0 + S // 5, 1)                                                  # a VPS reset: no speed across it
    assert b.process(pose(T0 + S // 5, (9.0, 9.0, 9.0)), T0 + S // 5, 1.2).speed is None


def test_origin_announcer_repeats_until_confirmed_or_exhausted():
    a = OriginAnnouncer(retry_period_s=1.0, max_attempts=3)
    assert not a.due(0.0)             # no autopilot yet
    a.on_autopilot(10.0)
    assert a.due(10.0)
    a.sent(10.0)
    assert not a.due(10.5) and a.due(11.0)
    a.sent(11.0)
    a.confirm()
    assert not a.due(20.0)
    a.on_autopilot(30.0)              # the autopilot came back (maybe rebooted): announce again
    assert a.due(30.0)
    for t in (30.0, 31.0, 32.0):
        a.sent(t)
    assert not a.due(40.0)            # gave up after max_attempts


def test_origin_range_checks():
    with pytest.raises(ValueError, match="latitude"):
        Origin(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="longitude"):
        Origin(0.0, 181.0, 0.0)
