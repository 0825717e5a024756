"""Issue 10 item 4: the bridge checks who feeds it (real rclpy publishers in a real graph, a pymavlink autopilot)."""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from rpa_common.qos import RELIABLE_QOS
from rpa_common.testing import DiagnosticsWatch, node_process, ros_context, wait_for

from rpa_interfaces.msg import AutopilotState
from rpa_sim.autopilot.peer import AutopilotPeer
from rpa_sim.autopilot.testing import pose_message

pytestmark = pytest.mark.ros
TOPIC = "vps/vehicle/pose_cov"


class Bridge(DiagnosticsWatch):
    """What the bridge reports: its diagnostics and whether it is connected."""

    def __init__(self, node) -> None:
        super().__init__(node, "mavlink_bridge")
        self.node = node
        self.connected = False
        node.create_subscription(AutopilotState, "autopilot/state", self._on_state, RELIABLE_QOS)

    def _on_state(self, msg: AutopilotState) -> None:
        self.connected = msg.connected


def publish(node, pub, usec_offset: int = 0) -> int:
    """A fresh pose; returns the usec the autopilot will see if it goes out."""
    stamp = node.get_clock().now().nanoseconds + usec_offset * 1000
    pub.publish(pose_message(PoseWithCovarianceStamped, stamp))
    return stamp // 1000


def goes_out(peer: AutopilotPeer, node, pub) -> bool:
    """Publish a fresh pose and wait briefly for it at the autopilot (call under wait_for: the rate cap may
    refuse one that comes right after the last one sent)."""
    usec = publish(node, pub)
    return arrived(peer, {usec}, 0.1) == {usec}


def arrived(peer: AutopilotPeer, usecs: set[int], timeout_s: float) -> set[int]:
    peer.wait_for("VISION_POSITION_ESTIMATE", count=len(usecs), timeout_s=timeout_s,
                  where=lambda m: m.usec in usecs)
    return {m.usec for m in peer.messages("VISION_POSITION_ESTIMATE")} & usecs


def test_poses_only_from_the_configured_node_while_it_is_the_one_publisher():
    with AutopilotPeer() as peer, node_process("rpa_mavlink_bridge", "bridge_node", params={
            "url": f"udpout:127.0.0.1:{peer.port}", "pose_publisher_node": "vps_node"}) as proc, \
            ros_context("vps_node") as vps, ros_context("intruder") as other:
        b = Bridge(vps)
        good = vps.create_publisher(PoseWithCovarianceStamped, TOPIC, RELIABLE_QOS)
        log = lambda: "\n".join(proc.output_lines)  # noqa: E731
        assert wait_for(lambda: good.get_subscription_count() > 0 and b.connected, 15), log()
        assert wait_for(lambda: "/vps_node" in b.values.get("pose_publishers", ""), 5), b.values
        assert wait_for(lambda: goes_out(peer, vps, good), 5), log()      # its poses go out

        bad = other.create_publisher(PoseWithCovarianceStamped, TOPIC, RELIABLE_QOS)  # a second publisher
        assert wait_for(lambda: bad.get_subscription_count() > 0, 10)
        assert wait_for(lambda: b.level == DiagnosticStatus.ERROR and "2 publishers" in b.message, 5), b.message
        assert "/intruder" in b.message and "/vps_node" in b.message
        refused = {publish(vps, good, i) for i in range(5)} | {publish(other, bad, 10 + i) for i in range(5)}
        assert wait_for(lambda: b.counter("dropped_foreign_publisher") >= 10, 5), b.values
        assert arrived(peer, refused, 1.0) == set()     # none of either: they cannot be told apart

        other.destroy_publisher(bad)                    # the intruder leaves: the VPS's poses flow again
        # (health may still be ERROR for the poses that stopped flowing meanwhile, until one goes out)
        assert wait_for(lambda: "2 publishers" not in b.message, 5), b.message
        assert wait_for(lambda: goes_out(peer, vps, good), 5), log()
        assert wait_for(lambda: b.level != DiagnosticStatus.ERROR, 5), b.message

        vps.destroy_publisher(good)                     # and a publisher of another node alone is refused too
        impostor = other.create_publisher(PoseWithCovarianceStamped, TOPIC, RELIABLE_QOS)
        assert wait_for(lambda: impostor.get_subscription_count() > 0, 10)
        assert wait_for(lambda: "published by /intruder, not /vps_node" in b.message, 5), b.message
        n = b.counter("dropped_foreign_publisher")
        alone = {publish(other, impostor, i) for i in range(3)}
        assert wait_for(lambda: b.counter("dropped_foreign_publisher") >= n + 3, 5), b.values
        assert arrived(peer, alone, 0.5) == set()


def test_by_default_any_publisher_feeds_it_but_a_second_one_is_an_error():
    with AutopilotPeer() as peer, node_process("rpa_mavlink_bridge", "bridge_node", params={
            "url": f"udpout:127.0.0.1:{peer.port}"}) as proc, \
            ros_context("mb_feeder_a") as a, ros_context("mb_feeder_b") as c:
        b = Bridge(a)
        pa = a.create_publisher(PoseWithCovarianceStamped, TOPIC, RELIABLE_QOS)
        assert wait_for(lambda: pa.get_subscription_count() > 0 and b.connected, 15), "\n".join(proc.output_lines)
        pc = c.create_publisher(PoseWithCovarianceStamped, TOPIC, RELIABLE_QOS)
        assert wait_for(lambda: pc.get_subscription_count() > 0, 10)
        assert wait_for(lambda: b.level == DiagnosticStatus.ERROR and "2 publishers" in b.message, 5), b.message
        assert wait_for(lambda: goes_out(peer, a, pa), 5)   # forwarded all the same, as configured
        assert wait_for(lambda: goes_out(peer, c, pc), 5), str({k: v for k, v in b.values.items() if "(1/s)" not in k})
        assert b.counter("dropped_foreign_publisher") == 0


# ---------------------------------------------------------------- the rule itself, without a graph
def _gate(allowed: str, pubs: list):
    from rpa_mavlink_bridge.feeders import PublisherGate

    return PublisherGate("/vps/vehicle/pose_cov", allowed, lambda: list(pubs), lambda: len(pubs))


def test_gate_rule_names_resolve_as_ros_does_and_only_a_lone_allowed_publisher_passes():
    from rpa_mavlink_bridge.feeders import Publisher, fully_qualified

    assert fully_qualified("vps_node", "/") == "/vps_node"
    assert fully_qualified("vps_node", "/drone1") == "/drone1/vps_node"
    assert fully_qualified("/other/vps_node", "/drone1") == "/other/vps_node"
    vps, twin = Publisher("/vps_node", "aa"), Publisher("/vps_node", "bb")
    unknown = Publisher("/_NODE_NAME_UNKNOWN_", "cc")  # discovery has the endpoint, not yet its node
    pubs: list = []
    g = _gate("/vps_node", pubs)
    assert not g.admits() and g.problem == ""           # nobody publishes: refused, but not an intruder
    pubs.append(vps)
    assert g.admits() and g.problem == ""
    for other in (twin, unknown):                       # a second endpoint, even of a node of the same name
        pubs.append(other)
        assert not g.admits() and g.problem.startswith("2 publishers") and "gid aa" in g.problem
        pubs.remove(other)
        assert g.admits()
    pubs[:] = [unknown]   # swapped, same count: the next poll (every 50 ms) sees it (README: what is left)
    g.refresh()
    assert not g.admits() and "not /vps_node" in g.problem
    anyone = _gate("", [vps, twin])
    assert anyone.admits()                              # accept-any mode forwards, and the poll reports it
    anyone.refresh()
    assert anyone.problem.startswith("2 publishers") and "refused" not in anyone.problem
