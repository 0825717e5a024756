"""Issue 22 item 1: signing that survives a restart (the state file), and a lock only a newer signed packet takes.

The packets are signed by pymavlink's own encoder, at the timestamps each test chooses.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import stat
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError
from rpa_common.testing import free_port, wait_for

from rpa_mavlink_bridge.link import LinkConfig, LinkState, MavlinkLink
from rpa_mavlink_bridge.signing import (
    NEW_STREAM_WINDOW,
    TICKS_PER_S,
    SignatureCheck,
    Verdict,
    signing_timestamp,
    state_file_for,
)
from rpa_sim.autopilot.peer import AutopilotPeer

KEY = hashlib.sha256(b"issue 22 signing state").digest()


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def signed(ts: int, link_id: int = 0, sysid: int = 1, compid: int = 1, key: bytes = KEY) -> object:
    """A HEARTBEAT signed by pymavlink at timestamp ``ts``, decoded back (its buffer keeps the signature)."""
    enc = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.signing.secret_key, enc.signing.link_id, enc.signing.timestamp = key, link_id, ts
    enc.signing.sign_outgoing = True
    buf = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(enc)
    assert int.from_bytes(buf[-12:-6], "little") == ts
    return mavlink2.MAVLink(None).parse_buffer(buf)[0]


def test_state_file_is_next_to_the_key():
    assert str(state_file_for("/etc/rpa-vision/mavlink.key")) == "/etc/rpa-vision/mavlink.key.timestamps"


def test_a_recorded_sequence_is_refused_after_a_clean_restart_and_the_live_stream_goes_on(tmp_path):
    state = tmp_path / "k.timestamps"
    now = signing_timestamp()
    recording = [signed(now + i * 10_000) for i in range(50)]  # 10 heartbeats/s for 5 s
    check = SignatureCheck(KEY, state)
    assert [check.check(m) for m in recording] == [Verdict.OK] * 50
    check.save(clean=True)
    # restart: the whole recording, in order, from the first packet on (each one a "new stream" before)
    again = SignatureCheck(KEY, state)
    assert again.restored == 1
    assert [again.check(m) for m in recording] == [Verdict.REPLAYED] * 50
    assert again.check(signed(now + 50 * 10_000)) == Verdict.OK  # the live autopilot's next packet
    # without a state file the same restart accepts the recording packet by packet (the attack)
    amnesic = SignatureCheck(KEY)
    assert all(amnesic.check(m) == Verdict.OK for m in recording)


def test_after_a_crash_only_the_unsaved_window_replays_and_the_live_stream_ends_it(tmp_path):
    """kill -9 loses what was accepted since the last write (at most save_period_s). Everything before it
    stays refused; the window itself is accepted once more, until the live stream's next packet, which is
    newer than all of it (the lock follows that one: see the takeover test)."""
    state = tmp_path / "k.timestamps"
    clock = Clock()
    now = signing_timestamp()
    check = SignatureCheck(KEY, state, save_period_s=2.0, clock=clock)
    saved = []
    for i in range(21):                           # 2 s at 10/s: written at start-up and when 2 s are due
        saved.append(signed(now + i * 10_000))
        assert check.check(saved[-1]) == Verdict.OK
        clock.t += 0.1
    doc = json.loads(state.read_text())
    assert doc["clean"] is False and doc["streams"] == [[0, 1, 1, now + 20 * 10_000]]
    unsaved = []
    for i in range(21, 39):                       # 1.8 s more, not written yet (rate limit), then kill -9
        clock.t += 0.1
        unsaved.append(signed(now + i * 10_000))
        assert check.check(unsaved[-1]) == Verdict.OK
    assert json.loads(state.read_text())["streams"] == [[0, 1, 1, now + 20 * 10_000]]
    restarted = SignatureCheck(KEY, state, save_period_s=2.0, clock=Clock())
    assert not restarted.restored_clean
    assert [restarted.check(m) for m in saved] == [Verdict.REPLAYED] * len(saved)
    assert restarted.check(unsaved[0]) == Verdict.OK          # the window: accepted once more ...
    assert restarted.check(signed(now + 40 * 10_000)) == Verdict.OK  # ... until the live stream goes on
    assert [restarted.check(m, takeover=True) for m in unsaved] == [Verdict.REPLAYED] * len(unsaved)
    assert [restarted.check(m) for m in unsaved] == [Verdict.REPLAYED] * len(unsaved)


def test_the_state_file_is_written_rate_limited_atomically_with_the_keys_mode(tmp_path):
    state = tmp_path / "k.timestamps"
    clock = Clock()
    now = signing_timestamp()
    os.umask(0o022)
    check = SignatureCheck(KEY, state, save_period_s=2.0, clock=clock)
    for i in range(1000):                        # 1000 packets over 10 s
        clock.t += 0.01
        assert check.check(signed(now + i + 1, link_id=i % 3)) == Verdict.OK
    assert 5 <= check.saves <= 7                 # once at start, then every 2 s: not per packet
    assert stat.S_IMODE(state.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.timestamps"]  # no temporary left behind
    check.save(clean=True)
    doc = json.loads(state.read_text())
    assert doc["clean"] is True and [s[:3] for s in doc["streams"]] == [[0, 1, 1], [1, 1, 1], [2, 1, 1]]


def test_an_unwritable_state_file_is_counted_and_checking_goes_on(tmp_path):
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")  # the key's "directory" is a file: nothing can be written there (even as root)
    check = SignatureCheck(KEY, not_a_dir / "k.timestamps")
    assert check.save_errors == 1 and "cannot write the signing state file" in check.last_save_error
    assert check.check(signed(signing_timestamp())) == Verdict.OK


@pytest.mark.parametrize("content", ['{"format": 1, "streams": [[0, 1, 1, -5]]}', "not json", "[]",
                                     '{"format": 9, "streams": []}'])
def test_a_damaged_state_file_is_one_line_that_says_what_to_do(tmp_path, content):
    state = tmp_path / "k.timestamps"
    state.write_text(content)
    with pytest.raises(UserError, match=r"not valid .*delete it to start afresh") as e:
        SignatureCheck(KEY, state)
    assert "\n" not in str(e.value)


def test_a_new_stream_more_than_a_minute_behind_our_clock_is_refused():
    check = SignatureCheck(KEY)
    now = signing_timestamp()
    assert check.check(signed(now - NEW_STREAM_WINDOW - TICKS_PER_S, link_id=1)) == Verdict.REPLAYED
    assert check.check(signed(now - NEW_STREAM_WINDOW + TICKS_PER_S, link_id=2)) == Verdict.OK


def test_a_takeover_needs_a_packet_newer_than_anything_seen():
    check = SignatureCheck(KEY)
    now = signing_timestamp()
    assert check.check(signed(now, sysid=1)) == Verdict.OK
    assert check.check(signed(now + 5, sysid=2)) == Verdict.OK
    # a stream the check never saw, validly signed, within the minute: enough for a packet, not for the lock
    assert check.check(signed(now + 3, link_id=4), takeover=True) == Verdict.REPLAYED
    assert check.check(signed(now + 6, link_id=4), takeover=True) == Verdict.OK
    assert check.check(signed(now + 7, key=bytes(32)), takeover=True) == Verdict.BAD_SIGNATURE


# ---- through the link, on real UDP sockets, a pymavlink autopilot on the other end -------------------------
class Replayer:
    """Another loopback port: plays recorded datagrams in order, at their pace, and counts what it receives."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.received: list[bytes] = []
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._recv, daemon=True)
        self._rx.start()
        self._tx: threading.Thread | None = None

    def _recv(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(TimeoutError, OSError):
                self.received.append(self.sock.recv(65535))

    def play(self, dest: tuple[str, int], recording: list[bytes], period_s: float) -> None:
        def run() -> None:
            for data in recording:
                if self._stop.is_set():
                    return
                with contextlib.suppress(OSError):
                    self.sock.sendto(data, dest)
                time.sleep(period_s)
        self._tx = threading.Thread(target=run, daemon=True)
        self._tx.start()

    def poses(self) -> int:
        dec = mavlink2.MAVLink(None)
        return sum(m.get_type() == "VISION_POSITION_ESTIMATE"
                   for d in list(self.received) for m in (dec.parse_buffer(d) or []))

    def close(self) -> None:
        self._stop.set()
        for t in (self._rx, self._tx):
            if t is not None:
                t.join(5)
        self.sock.close()


def recording_peer(port: int, recording: list[bytes]) -> AutopilotPeer:
    """A signed autopilot; every datagram it sends is also recorded, as a sniffer on the wire would."""
    peer = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0, signing_key=KEY)
    send = peer.send

    def send_and_record(msg: object) -> None:
        send(msg)
        recording.append(bytes(msg.get_msgbuf()))
    peer.send = send_and_record  # type: ignore[method-assign]
    return peer


def link_on(port: int, state: os.PathLike | str, **kw: object) -> MavlinkLink:
    return MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}", heartbeat_rate_hz=10.0, signing_key=KEY,
                                  signing_state_file=str(state), **kw)).start()


def pump_poses(link: MavlinkLink, seconds: float) -> int:
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        n += 1
        link.send(mavlink2.MAVLink_vision_position_estimate_message(n, 1.0, 2.0, 3.0, 0, 0, 0, [0.1] * 21, 0))
        time.sleep(1 / 30)
    return n


def replay_after_restart(port: int, state: str, recorded_s: float = 2.0, alone_s: float = 1.0,
                         poses_s: float = 2.0) -> tuple[int, int, object]:
    """The issue's attack A: record the signed autopilot's traffic, restart the link, replay the recording in
    order from another port; the real autopilot is silent for ``alone_s`` after the restart (the attacker is
    first on the wire), then carries on. Returns (poses the attacker got, poses the autopilot got, stats)."""
    recording: list[bytes] = []
    peer = recording_peer(port, recording).start()
    link = link_on(port, state)
    attacker = None
    try:
        assert wait_for(lambda: link.connected, 5)
        time.sleep(recorded_s)                           # signed traffic recorded off the wire
        peer.heartbeats_enabled = False
        link.close()                                     # the bridge restarts
        attacker = Replayer()
        attacker.play(("127.0.0.1", port), list(recording), 0.1)  # in order, from another port
        time.sleep(0.2)
        link = link_on(port, state)
        time.sleep(alone_s)
        peer.heartbeats_enabled = True
        wait_for(lambda: link.connected, 5)
        pump_poses(link, poses_s)
        time.sleep(0.2)
        return attacker.poses(), len(peer.messages("VISION_POSITION_ESTIMATE")), link.stats()
    finally:
        if attacker is not None:
            attacker.close()
        link.close()
        peer.stop()


def test_a_recorded_sequence_replayed_after_a_restart_gets_no_pose(tmp_path):
    """Attack A on the link: the issue measured 751 poses to the attacker and none to the real autopilot."""
    to_attacker, to_autopilot, st = replay_after_restart(free_port(), str(tmp_path / "k.timestamps"))
    print(f"replay after a restart: attacker {to_attacker} poses, real autopilot {to_autopilot}, "
          f"replays refused {st.rx_replayed}, foreign {st.rx_foreign}")
    assert to_attacker == 0
    assert to_autopilot > 40                              # 2 s at 30/s, once the real autopilot is heard
    assert st.rx_replayed >= 8                            # the attacker alone on the wire for 1 s: all refused
    assert st.peer_takeovers == 0 and st.peer_locks == 1


def test_a_rebooted_autopilot_on_a_new_port_takes_the_lock_at_once_and_after_a_bridge_restart(tmp_path):
    port = free_port()
    state = tmp_path / "k.timestamps"
    first = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0, signing_key=KEY).start()
    link = link_on(port, state, autopilot_timeout_s=3.0)
    second = third = None
    try:
        assert wait_for(lambda: link.connected, 5) and link.peer[1] == first.port
        first.stop()                                     # reboots: a new process, a new port, its clock moved on
        second = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0, signing_key=KEY).start()
        t0 = time.monotonic()
        assert wait_for(lambda: link.peer is not None and link.peer[1] == second.port, 3)
        took_s = time.monotonic() - t0
        assert took_s < 1.0 and link.state == LinkState.CONNECTED   # no wait for autopilot_timeout_s (3 s)
        assert link.stats().peer_takeovers == 1
        pump_poses(link, 0.5)
        assert wait_for(lambda: len(second.messages("VISION_POSITION_ESTIMATE")) >= 10, 3)
        link.close()                                     # the bridge restarts while the autopilot reboots again
        second.stop()
        third = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0, signing_key=KEY).start()
        link = link_on(port, state)
        assert wait_for(lambda: link.connected, 5) and link.peer[1] == third.port
        pump_poses(link, 0.5)
        assert wait_for(lambda: len(third.messages("VISION_POSITION_ESTIMATE")) >= 10, 3)
        assert third.conn.mav.signing.badsig_count == 0  # and our timestamps never went back for it
    finally:
        link.close()
        for p in (second, third):
            if p is not None:
                p.stop()


@pytest.mark.ros
def test_bridge_node_killed_and_restarted_keeps_a_recorded_sequence_out(tmp_path):
    """The issue's attack A end to end: bridge_node with a key file, kill -9 (no clean close: up to 2 s of
    accepted packets were not written), restart, the recording replayed from another port while the real
    autopilot goes on. The unsaved window may take the lock until the real autopilot's next heartbeat (0.1 s
    here, 1 s for ArduPilot); before the fix the attacker kept it and got 110 of 150 poses in 5 s."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rpa_common.qos import RELIABLE_QOS
    from rpa_common.testing import node_process, ros_context

    from rpa_mavlink_bridge.signing import load_signing_key
    from rpa_sim.autopilot.testing import pose_message

    key_file = tmp_path / "mavlink.key"
    key_file.write_text("issue 22 signing state\n")
    key_file.chmod(0o600)
    assert load_signing_key(key_file) == KEY
    port = free_port()
    params = {"url": f"udpin:127.0.0.1:{port}", "signing_key_file": str(key_file)}
    recording: list[bytes] = []
    peer = recording_peer(port, recording).start()
    attacker = None
    try:
        with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as first:
            assert wait_for(lambda: peer.messages("HEARTBEAT"), 20), "\n".join(first.output_lines)
            time.sleep(3.0)                                # signed traffic recorded; the state file written
            first.kill()                                   # kill -9: no clean close; the autopilot goes on
            first.wait(5)
        state = state_file_for(key_file)
        assert stat.S_IMODE(state.stat().st_mode) == 0o600 and json.loads(state.read_text())["clean"] is False
        attacker = Replayer()
        attacker.play(("127.0.0.1", port), list(recording), 0.1)
        with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as second, \
                ros_context("mb_replay_restart") as node:
            pub = node.create_publisher(PoseWithCovarianceStamped, "vps/vehicle/pose_cov", RELIABLE_QOS)
            assert wait_for(lambda: pub.get_subscription_count() > 0, 20), "\n".join(second.output_lines)
            peer.clear()
            t_end = time.monotonic() + 6.0                 # poses while the recording is played
            while time.monotonic() < t_end:
                pub.publish(pose_message(PoseWithCovarianceStamped, node.get_clock().now().nanoseconds))
                time.sleep(1 / 30)
            time.sleep(0.3)
        real = len(peer.messages("VISION_POSITION_ESTIMATE"))
    finally:
        if attacker is not None:
            attacker.close()
        peer.stop()
    print(f"bridge_node kill -9 + restart + replay: attacker {attacker.poses()} poses, real autopilot {real}")
    assert attacker.poses() <= 3                           # at most until the real autopilot's next heartbeat
    assert real > 120                                      # 6 s at 30/s: all but those
