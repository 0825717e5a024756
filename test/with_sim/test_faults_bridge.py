"""Regression tests of issue 9's bridge faults, without ROS: the core and the link against real pymavlink peers.

Each test reproduces one fault as it was seen, and fails on the code before the fix.
The ROS-graph half (logging, reset-counter order, use_sim_time, AutopilotState) is in
test_faults_bridge_node.py.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.testing import wait_for

from rpa_mavlink_bridge import frames, messages
from rpa_mavlink_bridge.bridge import BridgeConfig, DropReason, PoseSample, ResetCounterTracker, VisionBridge
from rpa_mavlink_bridge.link import LinkConfig, LinkState, MavlinkLink
from rpa_sim.autopilot.peer import AutopilotPeer

S = 1_000_000_000
T0 = 1000 * S
LEVEL = (0.0, 0.0, 0.0, 1.0)


def pose(stamp_ns: int = T0, position=(1.0, 2.0, 3.0), cov=None) -> PoseSample:
    c = None if cov is None else tuple(float(x) for x in np.asarray(cov).ravel())
    return PoseSample(stamp_ns, "map", position, LEVEL, c)


def vpe(usec: int, x: float = 1.0) -> object:
    return mavlink2.MAVLink_vision_position_estimate_message(usec, x, 2.0, 3.0, 0.0, 0.0, 0.0, [0.1] * 21, 0)


# ---------------------------------------------------------------- 1: values beyond float32
def test_fault1_a_value_beyond_float32_is_refused_with_a_reason_before_packing():
    b = VisionBridge(BridgeConfig())
    big_cov = np.diag([1e39, 1.0, 1.0, 0.01, 0.01, 0.01])
    d1 = b.process(pose(T0, position=(1e39, 0.0, 0.0)), T0, 0.0)
    d2 = b.process(pose(T0 + S // 10, cov=big_cov), T0 + S // 10, 0.1)
    assert (d1.dropped, d2.dropped) == (DropReason.OUT_OF_RANGE, DropReason.OUT_OF_RANGE)
    assert "position" in d1.detail and "covariance" in d2.detail
    assert b.counters["dropped_out_of_range"] == 2
    ok = b.process(pose(T0 + S // 5), T0 + S // 5, 0.2)  # and the next good pose goes out (nothing stuck)
    assert ok.position is not None
    messages.vision_position_estimate(ok.position).pack(mavlink2.MAVLink(None))  # packs without OverflowError


def test_fault1_nothing_raised_while_packing_escapes_the_link():
    with AutopilotPeer() as peer:
        link = MavlinkLink(LinkConfig(url=f"udpout:127.0.0.1:{peer.port}", heartbeat_rate_hz=5.0)).start()
        try:
            assert wait_for(lambda: link.connected, 5)
            assert link.send(vpe(1, x=1e39)) is False  # was: OverflowError: float too large to pack with f format
            assert link.stats().tx_errors == 1 and "OverflowError" in link.stats().errors
            assert link.send(vpe(2))  # the encoder and the link carry on
            assert peer.wait_for("VISION_POSITION_ESTIMATE", where=lambda m: m.usec == 2)
            assert link.thread_alive and link.connected
        finally:
            link.close()


# ---------------------------------------------------------------- 2: link errors of any kind
def test_fault2_a_serial_path_that_is_not_a_tty_is_retried_with_backoff():
    backoff = {"reconnect_max_period_s": 0.4} if "reconnect_max_period_s" in LinkConfig.__dataclass_fields__ else {}
    cfg = LinkConfig(url="/dev/null", reconnect_period_s=0.05, **backoff)  # (runs on the code before the fix too)
    link = MavlinkLink(cfg).start()
    times: list[float] = []
    try:
        def failures_seen() -> bool:
            n = link.stats().open_failures
            while len(times) < n:
                times.append(time.monotonic())
            return n >= 6

        assert wait_for(failures_seen, 15, interval_s=0.005), link.stats()  # was: the thread died on termios.error
        assert link.thread_alive and link.state == LinkState.OPENING
        st = link.stats()
        assert st.errors.get("termios.error", 0) >= 6, st.errors
        assert "termios.error" in st.error_messages["termios.error"] and "cannot open" in link.last_error
    finally:
        link.close()
    gaps = np.diff(times)
    expected = [0.05, 0.1, 0.2, 0.4, 0.4]  # doubling from reconnect_period_s up to reconnect_max_period_s
    assert all(g >= 0.8 * e for g, e in zip(gaps, expected, strict=False)), gaps
    assert gaps[-1] <= 0.4 + 1.0, gaps  # capped (with a margin for a loaded machine)


def test_fault2_an_unexpected_error_in_the_link_thread_restarts_it():
    with AutopilotPeer() as peer:
        link = MavlinkLink(LinkConfig(url=f"udpout:127.0.0.1:{peer.port}", heartbeat_rate_hz=10.0,
                                      reconnect_period_s=0.05)).start()
        try:
            assert wait_for(lambda: link.connected, 5)
            real = link._heartbeat
            calls = []

            def broken():
                calls.append(1)
                if len(calls) == 1:
                    raise RuntimeError("boom")
                return real()

            link._heartbeat = broken
            assert wait_for(lambda: link.stats().errors.get("RuntimeError", 0) >= 1, 5)
            assert wait_for(lambda: link.connected, 5)  # re-opened and re-detected
            assert link.thread_alive and link.stats().autopilot_losses == 1
        finally:
            link.close()


# ---------------------------------------------------------------- 4: covariance fallback says why
@pytest.mark.parametrize(("cov", "why"), [
    (np.diag([0.0, 1.0, 1.0, 0.01, 0.01, 0.01]), "zero or negative variance"),
    (np.full((6, 6), math.nan), "non-finite"),
    (np.diag([1e-320] * 6) + np.eye(6, k=1), "not computable"),  # variances that underflow: no correlation
])
def test_fault4_a_covariance_fallback_is_counted_and_explained(cov, why):
    b = VisionBridge(BridgeConfig())
    d = b.process(pose(cov=cov), T0, 0.0)
    assert d.covariance_from == "configured" and why in d.covariance_note
    assert b.counters["covariance_fallback"] == 1
    assert d.position.covariance[0] == pytest.approx(0.05 ** 2)


# ---------------------------------------------------------------- 5: covariance not PSD
def unpack21(c21) -> np.ndarray:
    m = np.zeros((6, 6))
    for k, (i, j) in enumerate(frames.UPPER_TRIANGLE_6):
        m[i, j] = m[j, i] = c21[k]
    return m


def test_fault5_a_covariance_that_is_not_psd_is_repaired_keeping_its_variances():
    from rpa_mavlink_bridge.bridge import repair_covariance  # new with the fix: the rest of the file runs without it

    cov = np.diag([1.0, 4.0, 9.0, 0.01, 0.02, 0.03])
    cov[0, 1] = cov[1, 0] = 5.0  # correlation 2.5: impossible
    cov[3, 5] = cov[5, 3] = -0.05  # correlation -2.9: impossible
    assert np.linalg.eigvalsh(cov).min() < 0
    fixed, what = repair_covariance(cov)
    assert "not positive semi-definite" in what
    assert np.diag(fixed) == pytest.approx(np.diag(cov))
    assert np.linalg.eigvalsh(fixed).min() > 0
    ok = np.diag([1.0, 4.0, 9.0, 0.01, 0.02, 0.03])
    ok[0, 2] = ok[2, 0] = 0.5
    same, none = repair_covariance(ok)
    assert none == "" and same == pytest.approx(ok)  # a valid covariance goes through untouched

    b = VisionBridge(BridgeConfig())
    d = b.process(pose(cov=cov), T0, 0.0)
    sent = unpack21(d.position.covariance)
    assert np.linalg.eigvalsh(sent).min() > -1e-12  # was: forwarded unchanged, with a negative eigenvalue
    assert [sent[i, i] for i in range(6)] == pytest.approx([4.0, 1.0, 9.0, 0.01, 0.02, 0.03])  # NED
    assert d.covariance_from == "message" and "repaired" in d.covariance_note
    assert b.counters["covariance_repaired"] == 1


# ---------------------------------------------------------------- 6: reset_counter pairing (core)
def test_fault6_a_pose_waits_for_the_status_of_its_own_stamp():
    from rpa_mavlink_bridge.bridge import StatusPairing  # new with the fix

    tracker = ResetCounterTracker()
    pairing = StatusPairing(0.1, tracker, clock=lambda: 0.0)
    tracker.record(T0, 3)
    pairing.add(pose(T0 + 1), 0.0)  # the pose of the next frame arrives before its status
    assert pairing.release(0.01) == []  # held: the latest counter (3) would be the old one
    tracker.record(T0 + 1, 4)
    released = pairing.release(0.02)
    assert [(p.stamp_ns, matched) for p, matched, _ in released] == [(T0 + 1, True)]
    assert tracker.lookup(T0 + 1) == 4
    pairing.add(pose(T0 + 2), 0.03)  # its status is lost
    pairing.add(pose(T0 + 3), 0.04)  # this one's status is in: it still waits behind the older pose
    tracker.record(T0 + 3, 6)
    released = pairing.release(0.05)  # a later frame's status came: the older one's never will
    assert [(p.stamp_ns, matched) for p, matched, _ in released] == [(T0 + 2, False), (T0 + 3, True)]
    assert tracker.lookup(T0 + 2) == 4  # the newest status before it, not the later frame's
    pairing.add(pose(T0 + 10), 0.1)
    assert pairing.release(0.15) == []
    assert [m for _, m, _ in pairing.release(0.2)] == [False]  # and nothing waits past wait_s
