"""Issue 22 item 2, in the core: a future-stamped VpsStatus or pose never becomes a reference, and a clock that
steps back resets ordering and pairing (faults B and C), with the staleness rule unchanged."""

from __future__ import annotations

from rpa_mavlink_bridge.bridge import BridgeConfig, DropReason, PoseSample, StatusPairing, VisionBridge

S = 1_000_000_000
MS = 1_000_000
T0 = 1000 * S
LEVEL = (0.0, 0.0, 0.0, 1.0)


def pose(stamp_ns: int) -> PoseSample:
    return PoseSample(stamp_ns, "map", (1.0, 2.0, 3.0), LEVEL, None)


def fly(bridge: VisionBridge, frames: int, t0: int, bad_status_at: int | None = None,
        resets_at: tuple[int, ...] = (), counter: int = 0, mono0_s: float = 0.0) -> tuple[int, list[tuple[int, int]]]:
    """30 Hz frames on a ROS clock that starts at ``t0`` (the monotonic clock at ``mono0_s``): the status arrives
    just after its pose (the usual order), plus one status stamped 1 h ahead at frame ``bad_status_at``.
    (unmatched poses, [(frame, counter)] sent)."""
    pairing = StatusPairing(0.1, bridge.reset)
    unmatched, sent = 0, []
    for i in range(frames):
        now = t0 + i * 33 * MS
        mono = mono0_s + i * 0.033
        stamp = now - 5 * MS
        if i in resets_at:
            counter += 1
        pairing.add(pose(stamp), now_s=mono)
        if i == bad_status_at:
            bridge.on_status(now + 3600 * S, counter, now)
        bridge.on_status(stamp, counter, now)
        for p, matched, _held in pairing.release(now_s=mono + 0.001):
            unmatched += not matched
            d = bridge.process(p, now, mono + 0.001)
            if d.position is not None:
                sent.append((i, d.position.reset_counter))
    return unmatched, sent


def test_a_status_stamped_an_hour_ahead_is_dropped_counted_and_never_the_pairing_reference():
    """Fault B: one such status left 322 of 400 later poses unmatched, and resets went out a frame late."""
    b = VisionBridge(BridgeConfig(rate_cap_hz=100.0))
    unmatched, sent = fly(b, 400, T0, bad_status_at=10, resets_at=(100, 200, 300))
    assert b.counters["status_future_stamp"] == 1
    assert unmatched == 0
    assert len(sent) == 400
    for i, counter in sent:                       # each reset on its own frame, not one late
        assert counter == sum(i >= r for r in (100, 200, 300)), (i, counter)


def test_a_status_within_max_future_s_is_kept():
    b = VisionBridge(BridgeConfig(max_future_s=1.0))
    assert b.on_status(T0 + 900 * MS, 3, T0) and b.reset.has(T0 + 900 * MS)
    assert not b.on_status(T0 + 1100 * MS, 4, T0) and b.reset.latest == 3


def test_a_future_pose_is_dropped_and_never_the_ordering_reference():
    b = VisionBridge(BridgeConfig(pose_timeout_s=2.0, max_future_s=1.0))
    assert b.process(pose(T0 + 1500 * MS), T0, 1.0).dropped == DropReason.FUTURE_STAMP  # the lesser limit
    assert b.process(pose(T0 + 3600 * S), T0, 1.1).dropped == DropReason.FUTURE_STAMP
    assert b.process(pose(T0 - 10 * MS), T0, 1.2).position is not None               # not out_of_order


def test_a_clock_stepped_back_60_s_resets_order_and_pairing_and_poses_flow_at_once():
    """Fault C: all 293 later poses were dropped as out of order until the clock caught up."""
    b = VisionBridge(BridgeConfig(rate_cap_hz=100.0))
    _, before = fly(b, 100, T0, resets_at=(50,))
    assert len(before) == 100
    back = T0 + 100 * 33 * MS - 60 * S            # the clock restarts 60 s earlier (a bag replayed again)
    unmatched, after = fly(b, 293, back, counter=1, mono0_s=3.4)
    assert b.counters["clock_steps_back"] == 1 and abs(b.last_clock_step_s - 60.0) < 0.1
    assert unmatched == 0 and len(after) == 293 and after[0][0] == 0   # from the first frame after the step
    assert b.counters["dropped_out_of_order"] == 0
    assert {c for _, c in after} == {1}           # the counter itself stays: no fake reset


def test_after_a_step_back_the_staleness_rule_is_unchanged():
    b = VisionBridge(BridgeConfig(pose_timeout_s=0.3))
    assert b.process(pose(T0), T0, 1.0).position is not None
    now = T0 - 60 * S
    assert b.observe_clock(now) == 60.0
    assert b.process(pose(T0), now, 2.0).dropped == DropReason.FUTURE_STAMP        # the old clock's pose
    assert b.process(pose(now - 310 * MS), now, 2.1).dropped == DropReason.STALE   # old on the new clock
    assert b.process(pose(now - 290 * MS), now, 2.2).position is not None
    assert b.observe_clock(now - 400 * MS) == 0.0  # jitter below CLOCK_STEP_BACK_S is not a step
