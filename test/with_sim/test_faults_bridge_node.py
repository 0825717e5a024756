"""Regression tests of issue 9's bridge faults in a real ROS graph, a real pymavlink peer decoding what goes out.

Each test reproduces one fault as it was seen, and fails on the code before the fix.
Every wait is on a condition with a deadline.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from rosgraph_msgs.msg import Clock
from rpa_common.qos import RELIABLE_QOS
from rpa_common.testing import DiagnosticsWatch, node_process, ros_context, wait_for

from rpa_interfaces.msg import AutopilotState, VpsStatus
from rpa_mavlink_bridge import frames
from rpa_sim.autopilot.peer import AutopilotPeer
from rpa_sim.autopilot.testing import pose_message, vpe_with, vps_status_message

pytestmark = pytest.mark.ros
S = 1_000_000_000
COV = np.diag([1.0, 4.0, 9.0, 0.01, 0.02, 0.03])


class Graph(DiagnosticsWatch):
    """The bridge's inputs, its outputs recorded, its diagnostics and its log lines."""

    def __init__(self, node, proc):
        super().__init__(node, "mavlink_bridge")
        self.node, self.proc = node, proc
        self.pose_pub = node.create_publisher(PoseWithCovarianceStamped, "vps/vehicle/pose_cov", RELIABLE_QOS)
        self.status_pub = node.create_publisher(VpsStatus, "vps/status", RELIABLE_QOS)
        self.states: list[AutopilotState] = []
        node.create_subscription(AutopilotState, "autopilot/state", self.states.append, RELIABLE_QOS)

    def out(self) -> str:
        return "\n".join(self.proc.output_lines)

    def lines(self, text: str) -> list[str]:
        return [line for line in list(self.proc.output_lines) if text in line]

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def after(self, t_ns: int) -> None:
        """Pace the input: return once the clock has passed ``t_ns``."""
        assert wait_for(lambda: self.now_ns() >= t_ns, 2)

    def ready(self, mode: str = "LOITER") -> None:
        assert wait_for(lambda: self.pose_pub.get_subscription_count() > 0, 15), self.out()
        assert wait_for(lambda: self.status_pub.get_subscription_count() > 0, 15), self.out()
        assert wait_for(lambda: any(s.connected and s.mode == mode for s in self.states), 10), self.out()

    def pose(self, stamp_ns: int, position=(1.0, 2.0, 3.0), q=(0.0, 0.0, 0.0, 1.0), cov=COV, frame="map"):
        self.pose_pub.publish(pose_message(PoseWithCovarianceStamped, stamp_ns, position, q, cov, frame))

    def status(self, stamp_ns: int, reset_counter: int) -> None:
        self.status_pub.publish(vps_status_message(stamp_ns, reset_counter))


def sim_clock(node, sim: dict) -> None:
    """Publish ``sim["t"]`` on /clock every 20 ms, advancing it 20 ms per tick (a test may move it)."""
    clock = node.create_publisher(Clock, "/clock", 10)

    def tick() -> None:
        sim["t"] += S // 50
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(sim["t"], S)
        clock.publish(c)

    node.create_timer(0.02, tick)


def bridge(peer: AutopilotPeer | None, **params):
    url = f"udpout:127.0.0.1:{peer.port}" if peer is not None else params.pop("url")
    return node_process("rpa_mavlink_bridge", "bridge_node", params={"url": url, **params})


# ---------------------------------------------------------------- 1
def test_fault1_a_value_beyond_float32_is_dropped_with_a_reason_and_the_node_carries_on():
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault1") as node:
        g = Graph(node, proc)
        g.ready()
        g.pose(g.now_ns(), position=(1e39, 0.0, 0.0))  # was: OverflowError in link._pack, the node died
        g.pose(g.now_ns(), cov=np.diag([1e39, 1.0, 1.0, 0.01, 0.01, 0.01]))
        s = g.now_ns()
        g.pose(s)
        assert vpe_with(peer, s // 1000).x == 2.0, g.out()
        assert wait_for(lambda: g.counter("dropped_out_of_range") == 2, 5), g.values
        assert wait_for(lambda: g.lines("pose dropped: out_of_range"), 3), g.out()
        assert proc.poll() is None and not g.lines("Traceback")


# ---------------------------------------------------------------- 2
def test_fault2_a_serial_path_that_is_not_a_tty_is_retried_logged_once_and_shows_as_error():
    with bridge(None, url="/dev/null", reconnect_period_s=0.1, reconnect_max_period_s=0.2) as proc, \
            ros_context("mb_fault2") as node:
        g = Graph(node, proc)
        assert wait_for(lambda: g.counter("link_errors_termios.error") >= 3, 15), (g.values, g.out())
        assert wait_for(lambda: g.counter("link_open_failures") >= 6, 10), g.values  # still retrying
        assert wait_for(lambda: g.level == DiagnosticStatus.ERROR and "cannot open" in g.message, 5), \
            g.message
        assert proc.poll() is None
        assert len(g.lines("termios.error")) == 1, g.out()  # once per kind, not once per retry


# ---------------------------------------------------------------- 3
def test_fault3_each_drop_reason_is_logged_throttled_on_its_own():
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault3") as node:
        g = Graph(node, proc)
        g.ready()
        # four different bad poses within well under 1.5 s (was: only the first reason was logged)
        g.pose(g.now_ns(), position=(math.nan, 0.0, 0.0))
        g.pose(g.now_ns(), q=(0.0, 0.0, 0.0, 2.0))
        g.pose(g.now_ns(), frame="odom")
        g.pose(g.now_ns() - S)
        reasons = ("not_finite", "bad_orientation", "wrong_frame", "stale")
        assert wait_for(lambda: all(g.lines(f"pose dropped: {r}") for r in reasons), 5), g.out()
        for _ in range(5):  # the same reason again at once stays throttled
            g.pose(g.now_ns(), position=(math.nan, 0.0, 0.0))
        assert wait_for(lambda: g.counter("dropped_not_finite") == 6, 5), g.values
        assert len(g.lines("pose dropped: not_finite")) == 1, g.out()
        assert "s old, limit 0.3 s" in g.lines("pose dropped: stale")[0]


# ---------------------------------------------------------------- 4
def test_fault4_a_covariance_fallback_is_logged_and_counted():
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault4") as node:
        g = Graph(node, proc)
        g.ready()
        s = g.now_ns()
        g.pose(s, cov=np.diag([0.0, 4.0, 9.0, 0.01, 0.02, 0.03]))  # a zero variance would claim certainty
        c = list(vpe_with(peer, s // 1000).covariance)
        assert [c[i] for i in (0, 6, 11)] == pytest.approx([0.05 ** 2] * 3)  # the configured noise went out
        assert wait_for(lambda: g.lines("configured noise used instead"), 5), g.out()  # was: silent
        assert "zero or negative variance" in g.lines("configured noise used instead")[0]
        assert wait_for(lambda: g.counter("covariance_fallback") == 1, 5), g.values


# ---------------------------------------------------------------- 5
def test_fault5_a_covariance_that_is_not_psd_is_repaired_as_documented():
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault5") as node:
        g = Graph(node, proc)
        g.ready()
        bad = COV.copy()
        bad[0, 1] = bad[1, 0] = 5.0  # |correlation| 2.5
        s = g.now_ns()
        g.pose(s, cov=bad)
        c21 = list(vpe_with(peer, s // 1000).covariance)
        m = np.zeros((6, 6))
        for k, (i, j) in enumerate(frames.UPPER_TRIANGLE_6):
            m[i, j] = m[j, i] = c21[k]
        assert np.linalg.eigvalsh(m).min() > -1e-6  # was: forwarded unchanged (eigenvalue -2.8)
        assert np.diag(m) == pytest.approx([4.0, 1.0, 9.0, 0.01, 0.02, 0.03], rel=1e-6)  # variances kept (NED)
        assert abs(m[0, 1]) < 2.0  # |cov| <= sqrt(4 * 1)
        assert wait_for(lambda: g.lines("repaired (variances kept)"), 5), g.out()
        assert wait_for(lambda: g.counter("covariance_repaired") == 1, 5), g.values


# ---------------------------------------------------------------- 6
@pytest.mark.parametrize("order", ["status_then_pose", "pose_then_status"])
def test_fault6_the_pose_of_a_frame_carries_that_frames_reset_counter(order):
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault6") as node:
        g = Graph(node, proc)
        g.ready()
        expected = {}
        s = g.now_ns()
        for i in range(20):  # 20 re-acquisitions, one per frame: every frame has a new counter
            g.after(s + S // 25)  # frames at 25 Hz, under the 30 Hz cap
            s, counter = g.now_ns(), (10 + i) % 256
            if order == "status_then_pose":  # vps_node's own order, back to back on two topics
                g.status(s, counter)
                g.pose(s)
            else:
                g.pose(s)
                g.status(s, counter)
            expected[s // 1000] = counter
            vpe_with(peer, s // 1000)
        got = {m.usec: m.reset_counter for m in peer.messages("VISION_POSITION_ESTIMATE")}
        wrong = {u: (got[u], c) for u, c in expected.items() if got.get(u) != c}
        assert not wrong, f"{len(wrong)} of 20 poses carried another frame's counter: {wrong}"
        # a frame whose status never comes goes out after the short wait, with the counter before it
        g.after(s + S // 25)
        s = g.now_ns()
        g.pose(s)
        assert vpe_with(peer, s // 1000).reset_counter == 29
        assert wait_for(lambda: g.counter("reset_counter_unmatched") == 1, 5), g.values


# ---------------------------------------------------------------- 7
def test_fault7_staleness_follows_the_node_clock_under_use_sim_time():
    sim = {"t": 1000 * S}  # simulated time, far behind the wall clock, advancing 20 ms per tick
    with AutopilotPeer() as peer, bridge(peer, use_sim_time=True) as proc, ros_context("mb_fault7") as node:
        g = Graph(node, proc)
        sim_clock(node, sim)
        g.ready()
        assert wait_for(lambda: g.values, 10), g.out()  # the bridge has been on the simulated clock for a while
        sim_t = sim["t"]
        g.pose(sim_t)  # stamped in simulated time: fresh on the node clock, ~1.8e9 s old on the wall clock
        assert vpe_with(peer, sim_t // 1000).x == 2.0, g.out()
        g.pose(g.now_ns())  # stamped on the wall clock: far in the simulated future
        assert wait_for(lambda: g.counter("dropped_future_stamp") == 1, 5), g.values
        assert g.counter("dropped_stale") == 0
    # and without use_sim_time, the same sim-stamped pose is stale, with a hint at the cause
    with AutopilotPeer() as peer, bridge(peer) as proc, ros_context("mb_fault7b") as node:
        g = Graph(node, proc)
        g.ready()
        g.pose(1000 * S)
        assert wait_for(lambda: g.lines("pose dropped: stale"), 5), g.out()
        assert "use_sim_time:=true" in g.lines("pose dropped: stale")[0]


# ---------------------------------------------------------------- 8
def test_fault8_a_connected_state_always_carries_the_heartbeats_content():
    peer = AutopilotPeer(heartbeat_rate_hz=10.0).start()
    try:
        with bridge(peer, autopilot_timeout_s=0.5) as proc, ros_context("mb_fault8") as node:
            g = Graph(node, proc)
            g.ready()
            connected = [s for s in g.states if s.connected]
            assert all((s.mode, s.system_id, s.link_state) == ("LOITER", 1, "connected") for s in connected), \
                [(s.mode, s.system_id) for s in connected]  # was: the first one had mode '' and system_id 0
            # the autopilot goes silent and comes back in another mode: no state says "connected, LOITER"
            peer.heartbeats_enabled = False
            assert wait_for(lambda: any(s.link_state == "lost" for s in g.states), 5), g.out()
            n = len(g.states)
            peer.mode = "GUIDED"
            peer.heartbeats_enabled = True
            assert wait_for(lambda: any(s.connected and s.mode == "GUIDED" for s in g.states[n:]), 5), g.out()
            again = [s for s in g.states[n:] if s.connected]
            assert all(s.mode == "GUIDED" for s in again), [s.mode for s in again]
    finally:
        peer.stop()


# ---------------------------------------------------------------- issue 22: B and C through the node
def test_issue22_a_future_status_and_a_clock_stepped_back_60_s_on_simulated_time():
    """B: one VpsStatus stamped 1 h ahead left 322 of 400 poses unmatched. C: after a 60 s backward step of
    /clock every later pose was dropped as out of order. Now: the status is dropped and counted, the step
    resets ordering and pairing, health says so, and poses reach the autopilot again within 1 s."""
    import time

    sim = {"t": 1000 * S}
    with AutopilotPeer() as peer, bridge(peer, use_sim_time=True) as proc, ros_context("mb_issue22") as node:
        g = Graph(node, proc)
        sim_clock(node, sim)
        g.ready()

        def fly(seconds: float, counter: int) -> list[int]:
            stamps = []
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                s = sim["t"]
                g.pose(s)
                g.status(s, counter)
                stamps.append(s)
                time.sleep(0.033)
            return stamps

        fly(0.5, 0)
        g.status(sim["t"] + 3600 * S, 0)             # fault B: one status an hour ahead
        after_b = fly(1.5, 1)
        assert wait_for(lambda: g.counter("status_future_stamp") == 1, 5), g.values
        got = [vpe_with(peer, s // 1000, timeout_s=2) for s in after_b[-5:]]
        assert all(m.reset_counter == 1 for m in got)
        assert g.counter("reset_counter_unmatched") == 0, g.values
        assert g.lines("VpsStatus dropped: stamped 3600")
        sim["t"] -= 60 * S                            # fault C: /clock steps back 60 s
        t_step = time.monotonic()
        after_c = fly(2.0, 1)
        first = next(i for i, s in enumerate(after_c)
                     if peer.wait_for("VISION_POSITION_ESTIMATE", where=lambda m, s=s: m.usec == s // 1000,
                                      timeout_s=0.2))
        recovered_s = first * 0.033
        print(f"clock stepped back 60 s: poses reach the autopilot again after ~{recovered_s:.2f} s "
              f"({time.monotonic() - t_step:.1f} s of flight)")
        assert recovered_s < 1.0
        assert vpe_with(peer, after_c[-1] // 1000).x == 2.0
        assert wait_for(lambda: g.counter("clock_steps_back") == 1, 5), g.values
        assert wait_for(lambda: g.level == DiagnosticStatus.WARN and "stepped back 60" in g.message, 5), g.message
        assert g.lines("the ROS clock stepped back 59.9") or g.lines("the ROS clock stepped back 60.0"), g.out()
        assert proc.poll() is None and not g.lines("Traceback")
