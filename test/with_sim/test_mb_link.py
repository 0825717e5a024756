"""MavlinkLink against real pymavlink peers on loopback: identity, heartbeat, detection, signing, reconnect."""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import os
import select
import socket
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError
from rpa_common.testing import free_port, wait_for

from rpa_mavlink_bridge.endpoint import parse_url
from rpa_mavlink_bridge.link import LinkConfig, LinkState, MavlinkLink
from rpa_mavlink_bridge.signing import load_signing_key
from rpa_sim.autopilot.peer import AutopilotPeer

KEY = hashlib.sha256(b"correct horse battery staple").digest()
OTHER_KEY = hashlib.sha256(b"a different passphrase").digest()


def vpe(usec: int = 1) -> object:
    return mavlink2.MAVLink_vision_position_estimate_message(usec, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, [0.1] * 21, 0)


def open_link(url: str, **kw: object) -> MavlinkLink:
    return MavlinkLink(LinkConfig(url=url, **kw)).start()


def test_heartbeat_identity_mavlink2_and_1hz_default():
    with AutopilotPeer() as peer:
        link = open_link(f"udpout:127.0.0.1:{peer.port}", system_id=42)
        try:
            assert wait_for(lambda: link.connected, 5)
            hbs = peer.wait_for("HEARTBEAT", count=4, timeout_s=6)
            assert len(hbs) >= 4
            times = [r.t_mono for r in peer.timed("HEARTBEAT")]
        finally:
            link.close()
    hb = hbs[0]
    assert hb.get_msgbuf()[0] == 0xFD                      # MAVLink 2 framing
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (42, 197)
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    intervals = [b - a for a, b in itertools.pairwise(times)]
    assert 0.7 < sum(intervals) / len(intervals) < 1.3      # about one per second
    assert (link.autopilot is None) and link.state == LinkState.CLOSED


def test_autopilot_detected_by_heartbeat_and_messages_delivered():
    with AutopilotPeer(system_id=7, component_id=1) as peer:
        link = open_link(f"udpout:127.0.0.1:{peer.port}", heartbeat_rate_hz=5.0)
        try:
            assert wait_for(lambda: link.connected, 5)
            assert (link.autopilot.system_id, link.autopilot.component_id) == (7, 1)
            assert link.generation == 1
            assert link.send(vpe(1234))
            got = peer.wait_for("VISION_POSITION_ESTIMATE")
            assert got and got[0].usec == 1234 and list(got[0].covariance) == pytest.approx([0.1] * 21)
            peer.send(mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_INFO, b"EKF3 IMU0 is using ExtNav"))
            assert wait_for(lambda: any(m.get_type() == "STATUSTEXT" for _, m in link.drain_received()), 3)
        finally:
            link.close()


def test_a_gcs_heartbeat_is_not_an_autopilot():
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    gcs.mav = mavlink2.MAVLink(gcs, srcSystem=255, srcComponent=190)
    port = gcs.port.getsockname()[1]
    link = open_link(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0)
    try:
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None  # it learns our address
        for _ in range(5):
            gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert wait_for(lambda: link.stats().rx_messages >= 5, 3)
        assert link.state == LinkState.WAITING and link.autopilot is None
    finally:
        link.close()
        gcs.close()


def test_signed_link_is_accepted_by_a_peer_with_the_key():
    with AutopilotPeer(signing_key=KEY) as peer:
        link = open_link(f"udpout:127.0.0.1:{peer.port}", signing_key=KEY, heartbeat_rate_hz=5.0)
        try:
            assert wait_for(lambda: link.connected, 5)     # the peer's signed heartbeats check out here too
            link.send(vpe(99))
            got = peer.wait_for("VISION_POSITION_ESTIMATE")
        finally:
            link.close()
        assert got and got[0].get_signed() and got[0].usec == 99
        assert peer.conn.mav.signing.badsig_count == 0


@pytest.mark.parametrize("link_key", [None, OTHER_KEY], ids=["unsigned", "wrong-key"])
def test_peer_with_a_key_refuses_unsigned_or_wrongly_signed_packets(link_key):
    with AutopilotPeer(signing_key=KEY) as peer:
        link = open_link(f"udpout:127.0.0.1:{peer.port}", signing_key=link_key, heartbeat_rate_hz=10.0)
        try:
            assert wait_for(lambda: len(peer.bad_data) >= 3, 5)
            link.send(vpe(5))
            n = len(peer.bad_data)  # three more (10 Hz heartbeats) and the VPE, sent before them, was judged too
            assert wait_for(lambda: len(peer.bad_data) >= n + 3, 5)
            assert all("signature" in str(m.reason).lower() for m in peer.bad_data)
            assert peer.messages("VISION_POSITION_ESTIMATE") == []
            assert peer.messages("HEARTBEAT") == []
            if link_key is not None:  # and our side refuses the peer's heartbeats, signed with a foreign key
                assert wait_for(lambda: link.stats().rx_bad_signature > 0, 5)
                assert link.autopilot is None
        finally:
            link.close()


def test_unsigned_autopilot_is_refused_by_a_signing_link():
    with AutopilotPeer() as peer:
        link = open_link(f"udpout:127.0.0.1:{peer.port}", signing_key=KEY, heartbeat_rate_hz=10.0)
        try:
            assert wait_for(lambda: link.stats().rx_bad_signature >= 2, 5)
            assert link.autopilot is None
        finally:
            link.close()


def test_udp_link_drop_and_recovery():
    peer = AutopilotPeer(heartbeat_rate_hz=10.0).start()
    port = peer.port
    link = open_link(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0, autopilot_timeout_s=0.5)
    try:
        assert wait_for(lambda: link.connected, 5)
        peer.stop()                                                    # the autopilot goes away
        assert wait_for(lambda: link.state == LinkState.LOST, 3)
        assert link.autopilot is None and link.stats().autopilot_losses == 1
        peer = AutopilotPeer(url=f"udpin:127.0.0.1:{port}", heartbeat_rate_hz=10.0).start()  # and comes back
        assert wait_for(lambda: link.connected, 5)
        assert link.generation == 2 and link.stats().opens >= 2
        link.send(vpe(77))
        assert peer.wait_for("VISION_POSITION_ESTIMATE", where=lambda m: m.usec == 77)
    finally:
        link.close()
        peer.stop()


def test_tcp_link_reconnects_after_the_server_closes():
    port = free_port(socket.SOCK_STREAM)
    server = _TcpAutopilot(port)
    link = open_link(f"tcp:127.0.0.1:{port}", heartbeat_rate_hz=10.0, reconnect_period_s=0.2)
    try:
        assert wait_for(lambda: link.connected, 5)
        server.close()
        assert wait_for(lambda: not link.connected, 5)
        assert link.send(vpe()) is False                        # refused at once, not blocked
        server = _TcpAutopilot(port)
        assert wait_for(lambda: link.connected, 5)
        link.send(vpe(31))
        assert wait_for(lambda: any(getattr(m, "usec", None) == 31 for m in server.received), 3)
    finally:
        link.close()
        server.close()


def test_serial_link_over_a_pty():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    peer_mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    peer_mav.robust_parsing = True
    received: list[object] = []
    stop = threading.Event()

    def autopilot() -> None:
        hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                0, 0, 0, 3)
        while not stop.is_set():
            os.write(master, hb.pack(peer_mav))
            deadline = time.monotonic() + 0.1
            while time.monotonic() < deadline:
                if select.select([master], [], [], 0.02)[0]:
                    received.extend(peer_mav.parse_buffer(os.read(master, 4096)) or [])

    t = threading.Thread(target=autopilot, daemon=True)
    t.start()
    link = open_link(path, baud=115200, heartbeat_rate_hz=10.0)
    try:
        assert link.endpoint.kind == "serial" and link.endpoint.baud == 115200
        assert wait_for(lambda: link.connected, 5)
        link.send(vpe(55))
        assert wait_for(lambda: any(getattr(m, "usec", None) == 55 for m in received), 3)
        stop.set()
        t.join(2)
        os.close(slave)
        os.close(master)                                          # the cable is pulled
        assert wait_for(lambda: link.state == LinkState.LOST, 3)
        assert wait_for(lambda: link.stats().open_failures >= 1, 3)  # and it keeps trying
    finally:
        link.close()
        stop.set()
        t.join(2)
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def test_send_never_blocks_and_counts_when_nothing_is_open():
    link = MavlinkLink(LinkConfig(url="tcp:127.0.0.1:9", reconnect_period_s=5.0)).start()  # nothing listens
    try:
        assert wait_for(lambda: link.stats().open_failures >= 1, 5)
        t0 = time.monotonic()
        assert all(link.send(vpe(i)) is False for i in range(100))
        assert time.monotonic() - t0 < 1.0
        assert link.stats().tx_dropped >= 100 and link.state == LinkState.OPENING
        assert "cannot open" in link.last_error
    finally:
        link.close()


@pytest.mark.parametrize(("url", "kind", "where"), [
    ("udpout:10.0.0.2:14550", "udpout", ("10.0.0.2", 14550)),
    ("udpin:0.0.0.0:14550", "udpin", ("0.0.0.0", 14550)),
    ("udp:127.0.0.1:14550", "udpin", ("127.0.0.1", 14550)),
    ("tcp:127.0.0.1:5760", "tcp", ("127.0.0.1", 5760)),
])
def test_parse_network_urls(url, kind, where):
    ep = parse_url(url)
    assert (ep.kind, (ep.host, ep.port)) == (kind, where)


def test_parse_serial_urls():
    assert parse_url("/dev/ttyAMA0", 57600) == parse_url("serial:/dev/ttyAMA0", 57600)
    ep = parse_url("/dev/ttyAMA0,921600", 57600)
    assert (ep.kind, ep.device, ep.baud) == ("serial", "/dev/ttyAMA0", 921600)


@pytest.mark.parametrize("url", ["udpout:14550", "tcp:host:port", "udpout:h:0", "bogus", "", "/dev/ttyS0,fast"])
def test_bad_urls_are_user_errors(url):
    with pytest.raises(UserError, match="link URL"):
        parse_url(url)


def test_signing_key_file_formats(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex().upper() + "\n")
    phrase = tmp_path / "phrase.key"
    phrase.write_text("correct horse battery staple\n")
    for f in (raw, hexfile, phrase):
        f.chmod(0o600)  # a key others may read is refused (test_mb_security.py)
    assert load_signing_key(raw) == load_signing_key(hexfile) == load_signing_key(phrase) == KEY
    (tmp_path / "empty.key").write_text("  \n")
    (tmp_path / "empty.key").chmod(0o600)
    with pytest.raises(UserError, match="empty"):
        load_signing_key(tmp_path / "empty.key")
    with pytest.raises(UserError, match="signing key file"):
        load_signing_key(tmp_path / "missing.key")


def test_bad_identity_is_a_user_error():
    with pytest.raises(UserError, match="system_id"):
        MavlinkLink(LinkConfig(url="udpout:127.0.0.1:14550", system_id=0))
    with pytest.raises(UserError, match="32 bytes"):
        MavlinkLink(LinkConfig(url="udpout:127.0.0.1:14550", signing_key=b"short"))


# ---------------------------------------------------------------- helpers
class _TcpAutopilot:
    """A pymavlink tcpin: endpoint (a TCP server, as SITL is) sending heartbeats and recording."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=1, srcComponent=1)
        self.conn.mav.robust_parsing = True
        self.conn.first_byte = False
        self.received: list[object] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
                next_hb = time.monotonic() + 0.1
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.02)
            except OSError:
                return
            if m is not None:
                self.received.append(m)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.conn.close()
