"""Issue 10: the link locks onto its autopilot, and signing refuses what it must (real UDP sockets, pymavlink peers).

The attacks are the issue's, on loopback: one-byte garbage from another port every 10 ms,
a fake autopilot's heartbeats from another port, unsigned packets while signing is on,
and a captured signed packet played again. Each test checks that the poses keep reaching
the real autopilot and that the attacker receives nothing.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import socket
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError
from rpa_common.testing import free_port, wait_for

from rpa_mavlink_bridge.link import LinkConfig, LinkState, MavlinkLink
from rpa_mavlink_bridge.signing import load_signing_key
from rpa_sim.autopilot.peer import AutopilotPeer

KEY = hashlib.sha256(b"issue 10 test passphrase").digest()


def vpe(usec: int) -> object:
    return mavlink2.MAVLink_vision_position_estimate_message(usec, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, [0.1] * 21, 0)


class Attacker:
    """A UDP socket on another loopback port: sends what it is told, counts every datagram it receives."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.received: list[bytes] = []
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._recv, daemon=True)]
        self._threads[0].start()

    def _recv(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(TimeoutError, OSError):
                self.received.append(self.sock.recv(65535))

    def flood(self, dest: tuple[str, int], payload: bytes, period_s: float = 0.01) -> None:
        def run() -> None:
            while not self._stop.is_set():
                with contextlib.suppress(OSError):
                    self.sock.sendto(payload, dest)
                time.sleep(period_s)
        t = threading.Thread(target=run, daemon=True)
        t.start()
        self._threads.append(t)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.sock.close()


def udpin_link(**kw: object) -> tuple[MavlinkLink, tuple[str, int]]:
    port = free_port()  # a fixed port: a re-open binds the same one
    link = MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}", heartbeat_rate_hz=10.0, **kw)).start()
    assert wait_for(lambda: link.local_address is not None, 5)
    return link, ("127.0.0.1", port)


def send_poses(link: MavlinkLink, peer: AutopilotPeer, n: int = 60, period_s: float = 0.02) -> tuple[int, int]:
    """Send n VISION_POSITION_ESTIMATEs paced at period_s; (sent, received by the real peer)."""
    base = int(time.monotonic() * 1e6)
    usecs = [base + i for i in range(n)]
    for u in usecs:
        link.send(vpe(u))
        time.sleep(period_s)
    wanted = set(usecs)
    wait_for(lambda: len(wanted & {m.usec for m in peer.messages("VISION_POSITION_ESTIMATE")}) == n, 3)
    return n, len(wanted & {m.usec for m in peer.messages("VISION_POSITION_ESTIMATE")})


def peer_port(peer: AutopilotPeer) -> int:
    return peer.conn.port.getsockname()[1]


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_garbage_from_another_port_every_10ms_never_moves_the_destination(key):
    link, addr = udpin_link(signing_key=key)
    attacker = Attacker()
    attacker.flood(addr, b"\x00")  # from before the autopilot is heard, through the whole run
    peer = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=5.0, signing_key=key).start()
    try:
        assert wait_for(lambda: link.connected, 5)
        assert link.peer is not None and link.peer[1] == peer_port(peer)
        sent, got = send_poses(link, peer)
        assert got == sent                              # the issue saw 0.2/s of 29.2/s reach the autopilot
        assert attacker.received == []                  # and the attacker received 151 poses
        st = link.stats()
        assert st.rx_foreign > 0 and st.peer_locks == 1 and link.peer[1] == peer_port(peer)
    finally:
        attacker.close()
        peer.stop()
        link.close()


def test_fake_autopilot_heartbeats_from_another_port_get_nothing():
    link, addr = udpin_link()
    peer = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=5.0).start()
    fake = None
    try:
        assert wait_for(lambda: link.connected, 5)
        # the same system and component as the real one, heartbeats four times as often
        fake = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=20.0).start()
        assert wait_for(lambda: link.stats().rx_foreign >= 10, 5)
        sent, got = send_poses(link, peer)
        assert got == sent
        assert fake.messages("VISION_POSITION_ESTIMATE") == [] and fake.snapshot() == []  # not even our heartbeat
        assert link.peer[1] == peer_port(peer) and link.stats().peer_locks == 1
    finally:
        if fake is not None:
            fake.stop()
        peer.stop()
        link.close()


def test_with_signing_an_unsigned_fake_autopilot_never_takes_the_lock():
    link, addr = udpin_link(signing_key=KEY)
    fake = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=20.0).start()  # first on the wire
    peer = None
    try:
        assert wait_for(lambda: link.stats().rx_unsigned >= 5, 5)
        assert link.peer is None and link.state == LinkState.WAITING
        peer = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=5.0, signing_key=KEY).start()
        assert wait_for(lambda: link.connected, 5)
        assert link.peer[1] == peer_port(peer)
        sent, got = send_poses(link, peer, n=30)
        assert got == sent
        assert fake.snapshot() == []
    finally:
        fake.stop()
        if peer is not None:
            peer.stop()
        link.close()


def test_a_replayed_signed_packet_is_refused_and_counted():
    link, addr = udpin_link(signing_key=KEY, autopilot_timeout_s=0.5)
    peer = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=10.0, signing_key=KEY).start()
    try:
        assert wait_for(lambda: link.connected, 5)
        text = mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_INFO, b"captured once")
        peer.send(text)
        captured = bytes(text.get_msgbuf())             # the signed bytes as they went on the wire
        assert captured[2] & 0x01 and len(captured) > 13
        got: list[object] = []

        def texts() -> int:
            got.extend(m for _, m in link.drain_received() if m.get_type() == "STATUSTEXT")
            return len(got)

        assert wait_for(lambda: texts() == 1, 3)
        for _ in range(3):                               # played again from the autopilot's own address
            peer.conn.port.sendto(captured, peer.conn.destination_addr)
        assert wait_for(lambda: link.stats().rx_replayed >= 3, 3)
        time.sleep(0.2)
        assert texts() == 1                              # delivered once, never again
        assert link.stats().rx_bad_signature >= 3

        # the autopilot falls silent: a replay of its heartbeat cannot take the lock after the re-open
        hb = peer.heartbeat()
        peer.send(hb)
        hb_bytes = bytes(hb.get_msgbuf())
        peer.heartbeats_enabled = False
        assert wait_for(lambda: link.state == LinkState.LOST, 3)
        attacker = Attacker()
        try:
            replays = link.stats().rx_replayed
            attacker.flood(addr, hb_bytes, period_s=0.02)
            assert wait_for(lambda: link.stats().rx_replayed >= replays + 10, 5)
            assert link.state == LinkState.LOST and link.peer is None and attacker.received == []
        finally:
            attacker.close()
    finally:
        peer.stop()
        link.close()


def test_the_lock_moves_only_after_the_autopilot_was_silent_for_autopilot_timeout_s():
    link, addr = udpin_link(autopilot_timeout_s=0.6)
    first = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=10.0).start()
    second = None
    try:
        assert wait_for(lambda: link.connected, 5)
        assert link.peer[1] == peer_port(first)
        first.stop()                                     # the autopilot reboots ...
        second = AutopilotPeer(f"udpout:127.0.0.1:{addr[1]}", heartbeat_rate_hz=10.0).start()  # ... on a new port
        t0 = time.monotonic()
        assert wait_for(lambda: link.state == LinkState.LOST, 3)
        assert time.monotonic() - t0 > 0.3               # not before the old peer's silence ran out
        assert link.stats().rx_foreign > 0              # its heartbeats were dropped meanwhile
        assert wait_for(lambda: link.connected, 5)       # re-opened, locked onto the first valid heartbeat
        assert link.peer[1] == peer_port(second) and link.stats().peer_locks == 2 and link.generation == 2
        sent, got = send_poses(link, second, n=20)
        assert got == sent
    finally:
        if second is not None:
            second.stop()
        link.close()


def test_outgoing_signatures_follow_the_spec_timestamps_and_link_id():
    """Timestamps in 10 us units since 2015-01-01 (computed here from the calendar), strictly increasing;
    the configured link ID."""
    with AutopilotPeer(signing_key=KEY) as peer:
        link = MavlinkLink(LinkConfig(url=f"udpout:127.0.0.1:{peer.port}", signing_key=KEY, signing_link_id=7,
                                      heartbeat_rate_hz=10.0)).start()
        try:
            assert wait_for(lambda: link.connected, 5)
            for i in range(20):
                link.send(vpe(i + 1))
            msgs = peer.wait_for("VISION_POSITION_ESTIMATE", count=20) + peer.messages("HEARTBEAT")
        finally:
            link.close()
    epoch = datetime(2015, 1, 1, tzinfo=UTC).timestamp()
    now = (time.time() - epoch) * 1e5
    stamps = []
    for m in peer.messages("VISION_POSITION_ESTIMATE"):
        buf = bytes(m.get_msgbuf())
        assert m.get_signed() and m.get_link_id() == 7 and buf[-13] == 7
        stamps.append(int.from_bytes(buf[-12:-6], "little"))
    assert len(msgs) >= 20 and all(b > a for a, b in itertools.pairwise(stamps))
    assert abs(stamps[-1] - now) < 5 * 1e5              # within 5 s of the wall clock


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_key_file_others_may_read_is_refused(tmp_path, mode):
    f = tmp_path / "k"
    f.write_text("a passphrase\n")
    f.chmod(mode)
    with pytest.raises(UserError, match=r"accessible by group or others .*chmod 600") as e:
        load_signing_key(f)
    assert "\n" not in str(e.value)
    f.chmod(0o600)
    assert load_signing_key(f) == hashlib.sha256(b"a passphrase").digest()


def test_keygen_writes_a_600_key_refuses_to_overwrite_and_the_key_signs_a_link(tmp_path):
    path = tmp_path / "sub.key"
    run = [sys.executable, "-m", "rpa_mavlink_bridge.keygen", str(path)]
    out = subprocess.run(run, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert (path.stat().st_mode & 0o777) == 0o600
    passphrase = path.read_text().strip()
    assert len(passphrase) >= 40 and "signing setup $(cat " in out.stdout and str(path) in out.stdout
    assert passphrase not in out.stdout                   # the secret is not printed
    key = hashlib.sha256(passphrase.encode("ascii")).digest()  # MAVProxy's passphrase_to_key
    assert load_signing_key(path) == key
    again = subprocess.run(run, capture_output=True, text=True, timeout=30)
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "--force" in again.stderr
    assert path.read_text().strip() == passphrase
    forced = subprocess.run([*run, "--force"], capture_output=True, text=True, timeout=30)
    assert forced.returncode == 0 and path.read_text().strip() != passphrase
    assert (path.stat().st_mode & 0o777) == 0o600
    with AutopilotPeer(signing_key=load_signing_key(path)) as peer:  # the file configures a working link
        link = MavlinkLink(LinkConfig(url=f"udpout:127.0.0.1:{peer.port}", signing_key=load_signing_key(path),
                                      heartbeat_rate_hz=10.0)).start()
        try:
            assert wait_for(lambda: link.connected, 5)
            assert peer.wait_for("HEARTBEAT") and peer.conn.mav.signing.badsig_count == 0
        finally:
            link.close()


@pytest.mark.ros
def test_bridge_node_on_udpin_keeps_its_pose_rate_under_both_attacks():
    """The issue's measurement through the node: 30 Hz of poses to the real autopilot (issue: 29.2/s fell to
    0.2/s), while garbage every 10 ms and a fake autopilot's heartbeats come from other ports."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rpa_common.qos import RELIABLE_QOS
    from rpa_common.testing import node_process, ros_context

    from rpa_sim.autopilot.testing import pose_message

    port = free_port()
    with node_process("rpa_mavlink_bridge", "bridge_node", params={"url": f"udpin:127.0.0.1:{port}"}) as proc, \
            ros_context("mb_attack") as node:
        peer = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=2.0).start()
        garbage, fake = Attacker(), None
        try:
            pub = node.create_publisher(PoseWithCovarianceStamped, "vps/vehicle/pose_cov", RELIABLE_QOS)
            assert wait_for(lambda: pub.get_subscription_count() > 0 and peer.messages("HEARTBEAT"), 20), \
                "\n".join(proc.output_lines)
            garbage.flood(("127.0.0.1", port), b"\x00")
            fake = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=20.0).start()
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                pub.publish(pose_message(PoseWithCovarianceStamped, node.get_clock().now().nanoseconds))
                time.sleep(1 / 30)
            time.sleep(0.3)
            times = [r.t_mono for r in peer.timed("VISION_POSITION_ESTIMATE") if r.t_mono > t_end - 2.5]
            rate = len(times) / 2.5
        finally:
            garbage.close()
            if fake is not None:
                fake.stop()
            peer.stop()
    print(f"bridge_node under attack: {rate:.1f} poses/s reached the real autopilot, attackers got 0")
    assert rate > 20.0, f"{rate:.1f} poses/s reached the autopilot"
    assert garbage.received == [] and fake.snapshot() == []
