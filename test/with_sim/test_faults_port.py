"""Issue 22 item 3: one bridge per link. udpin binds its port exclusively; a second bridge fails at once with
one line naming the port (fault D: two bridges shared a port, the autopilot got 301 of 480 poses twice)."""

from __future__ import annotations

import socket
import subprocess
import time

import pytest
from rpa_common.errors import UserError
from rpa_common.testing import free_port, resolve, wait_for

from rpa_mavlink_bridge.endpoint import exposure_warning, parse_url
from rpa_mavlink_bridge.link import LinkConfig, LinkState, MavlinkLink
from rpa_sim.autopilot.peer import AutopilotPeer


def test_a_second_link_on_the_same_udpin_port_fails_its_start_in_one_line_naming_the_port():
    port = free_port()
    first = MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}")).start()
    try:
        second = MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}"))
        with pytest.raises(UserError) as e:
            second.start()
        assert f"UDP port {port} is already in use" in str(e.value) and "\n" not in str(e.value)
        second.close()
        assert wait_for(lambda: first.local_address == ("127.0.0.1", port), 5)
    finally:
        first.close()


def test_a_passive_listener_cannot_share_the_port_even_with_reuseaddr_and_reuseport():
    """The 1.0 s gap the issue saw came from a listener that shared the port and took some datagrams."""
    port = free_port()
    link = MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}")).start()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert wait_for(lambda: link.local_address is not None, 5)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        with pytest.raises(OSError, match="in use"):
            listener.bind(("127.0.0.1", port))
    finally:
        listener.close()
        link.close()


def test_the_link_rebinds_its_own_port_after_an_autopilot_loss():
    port = free_port()
    link = MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}", autopilot_timeout_s=0.5,
                                  heartbeat_rate_hz=10.0)).start()
    peer = AutopilotPeer(f"udpout:127.0.0.1:{port}", heartbeat_rate_hz=10.0).start()
    try:
        assert wait_for(lambda: link.connected, 5)
        peer.heartbeats_enabled = False
        assert wait_for(lambda: link.state == LinkState.LOST, 3)
        peer.heartbeats_enabled = True
        assert wait_for(lambda: link.connected, 5) and link.stats().opens >= 2
        assert link.stats().open_failures == 0
    finally:
        peer.stop()
        link.close()


def test_udpin_on_every_interface_is_warned_about():
    assert "every network interface" in exposure_warning(parse_url("udpin:0.0.0.0:14550"))
    assert "udpin:127.0.0.1:14550" in exposure_warning(parse_url("udpin:0.0.0.0:14550"))
    assert exposure_warning(parse_url("udpin:127.0.0.1:14550")) == ""
    assert exposure_warning(parse_url("udpout:0.0.0.0:14550")) == ""


@pytest.mark.ros
def test_two_bridges_started_at_once_on_one_port_one_runs_the_other_fails_in_one_line():
    port = free_port()
    cmd = [resolve("rpa_mavlink_bridge", "bridge_node"), "--ros-args", "-p", f"url:=udpin:0.0.0.0:{port}"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    try:
        assert wait_for(lambda: any(p.poll() is not None for p in procs), 30), "neither bridge failed"
        failed = next(p for p in procs if p.poll() is not None)
        running = next(p for p in procs if p is not failed)
        time.sleep(1.0)
        assert running.poll() is None
        err = failed.stderr.read()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        print(f"second bridge: rc {failed.returncode}: {lines}")
        assert failed.returncode == 2 and len(lines) == 1, err
        assert f"UDP port {port} is already in use" in lines[0] and "Traceback" not in err
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
        outs = [p.communicate(timeout=15) for p in procs]
    assert any("every network interface" in o + e for o, e in outs)  # the running one warned about 0.0.0.0
