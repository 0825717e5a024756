"""The aircraft's ROS graph stays on the aircraft: the shipped Fast DDS profile against an injector.

An injecting publisher runs in its own process, in a network namespace joined to this host by a
veth pair (a laptop on the aircraft's Wi-Fi), or bound to this host's own non-loopback address,
with UDP on that interface only. It sends its discovery announcements to the standard multicast
group and straight to the victims' address on that link (well-known ports, and every
non-loopback port the victims have open). Four subscribers run beside it, each in its own
process (Fast DDS reads its XML profile once per process):

* ``isolated``  the shipped profile, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (./rpa test, the unit)
* ``isolated_subnet`` the shipped profile, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
* ``control``   the profile as it was before issue 10 (no interface list), LOCALHOST
* ``opened``    the shipped profile opened by RPA_DDS_ALLOW=<that address> (the one switch)
* ``opened_elsewhere`` (when this host has another non-loopback address) the switch opened to that
  other network only: it opens what it names and nothing else

``control`` and ``opened`` must discover the injector and receive its messages: that proves the
injector works and sets the time window. Only after both have received plenty (and a grace
period after that) are the isolated ones judged: no publisher seen, no message received.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rpa_common.errors import UserError
from rpa_common.testing import wait_for

from rpa_vision_bringup.dds_profile import host_ipv4, render, resolve_allow, write_profile
from rpa_vision_bringup.dds_profile import main as dds_profile_main

HERE = Path(__file__).resolve().parent
SHIPPED = HERE.parent / "config" / "fastdds_shm.xml"
PEER = HERE / "dds_peer.py"
# Names, subnets and domains must differ between concurrent runs even when a test seeded `random`.
RNG = random.SystemRandom()
GRACE_S = 5.0          # after the controls received their messages, time the isolated ones get too
DISCOVERY_TIMEOUT_S = 90.0


# --------------------------------------------------------------------------- the switch, unit level

IFACES = {"lo": "127.0.0.1", "eth0": "192.0.2.2", "wlan0": "192.168.4.7"}


def test_allow_resolves_interfaces_addresses_and_cidrs():
    assert resolve_allow("wlan0", IFACES) == ["192.168.4.7"]
    assert resolve_allow("192.0.2.2", IFACES) == ["192.0.2.2"]
    assert resolve_allow("192.168.4.0/24", IFACES) == ["192.168.4.7"]
    assert resolve_allow(" wlan0 , 192.168.0.0/16,eth0", IFACES) == ["192.168.4.7", "192.0.2.2"]


@pytest.mark.parametrize(("spec", "message"), [
    ("", "names nothing"),
    ("wlan9", "neither an interface of this host nor an IPv4 address"),
    ("10.9.0.0/24", "matches no address of this host .*wlan0 192.168.4.7"),
    ("10.9.0.1", "matches no address of this host"),
    ("fe80::/64", "not IPv4"),
])
def test_allow_refuses_what_matches_nothing(spec, message):
    with pytest.raises(UserError, match=message):
        resolve_allow(spec, IFACES)


def test_render_adds_addresses_to_the_one_whitelist_and_keeps_shared_memory():
    import xml.etree.ElementTree as ET

    shipped = SHIPPED.read_text()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}

    def whitelist(text):
        root = ET.fromstring(text.encode())  # the whole file, declaration included
        return [a.text for a in root.findall(".//f:interfaceWhiteList/f:address", ns)], \
            [t.text for t in root.findall(".//f:transport_descriptor/f:type", ns)]

    assert whitelist(shipped) == (["127.0.0.1"], ["SHM", "UDPv4"])
    assert whitelist(render(shipped, ["192.168.4.7", "127.0.0.1"])) == (["127.0.0.1", "192.168.4.7"], ["SHM", "UDPv4"])
    # Closed: discovery by unicast on loopback; opened: the standard multicast discovery.
    assert "<initialPeersList>" in shipped and "<initialPeersList>" not in render(shipped, ["192.168.4.7"])
    with pytest.raises(UserError, match="exactly one interfaceWhiteList"):
        render(shipped.replace("interfaceWhiteList", "x"), ["10.0.0.1"])


def test_cli_writes_atomically_and_refuses_with_one_line(tmp_path, capsys):
    out = tmp_path / "p.xml"
    assert dds_profile_main(["--allow", "lo", "-o", str(out), "--template", str(SHIPPED)]) == 0
    assert capsys.readouterr().out.strip() == str(out) and out.read_text().count("<address>") == 1
    assert list(tmp_path.iterdir()) == [out]
    broken = tmp_path / "broken.xml"
    broken.write_text(SHIPPED.read_text().replace("</profiles>", ""))
    assert dds_profile_main(["--allow", "lo", "-o", str(tmp_path / "q.xml"), "--template", str(broken)]) == 2
    assert "is not valid XML" in capsys.readouterr().err and not (tmp_path / "q.xml").exists()
    assert dds_profile_main(["--allow", "10.255.255.0/30", "-o", str(out), "--template", str(SHIPPED)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dds_profile: error: RPA_DDS_ALLOW: '10.255.255.0/30' matches no address") and "\n" not in err


def test_host_interfaces_include_loopback():
    assert host_ipv4().get("lo") == "127.0.0.1"


# --------------------------------------------------------------------------- the graph, process level

@pytest.fixture
def one_at_a_time():
    """One injection test per host at a time: they share the host's interfaces, ports and loopback.

    Two copies run at once (e.g. two developers' suites) were seen to let the host_address case's
    injector reach the SUBNET subscriber; the cause is not known (see docs/security.md).
    """
    with open("/tmp/rpa_dds_isolation.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


@pytest.fixture(params=["netns", "host_address"])
def injector_net(request, one_at_a_time):
    """Where the injector sits: ``(victim_address, injector_address, command_prefix)``.

    ``netns``: another network stack (a network namespace joined to this host by a veth pair, as a
    laptop on the Wi-Fi is); the victims' side of the pair is the "Wi-Fi address". Needs root,
    iproute2 and util-linux. ``host_address``: this host's own non-loopback address.
    """
    if request.param == "host_address":
        ext = next((a for a in host_ipv4().values() if not a.startswith("127.")), None)
        if ext is None:
            pytest.skip("this host has no non-loopback IPv4 address to put an injecting publisher on")
        yield ext, ext, []
        return
    if os.geteuid() != 0 or not all(shutil.which(t) for t in ("ip", "unshare", "nsenter")):
        pytest.skip("a network namespace needs root, iproute2 (ip) and util-linux (unshare, nsenter)")
    # The namespace lives as long as a process of ours holds it: no name under /run/netns that a
    # concurrent run could share or delete.
    holder = subprocess.Popen(["unshare", "--net", "sleep", "infinity"])
    tag = f"{RNG.getrandbits(24):06x}"
    host_if, net = f"rpa{tag}a", f"10.213.{RNG.randint(1, 254)}"
    netns = f"--net=/proc/{holder.pid}/ns/net"
    created = False
    try:
        assert wait_for(lambda: os.readlink(f"/proc/{holder.pid}/ns/net") != os.readlink("/proc/self/ns/net"), 10)
        setup = [["ip", "link", "add", host_if, "type", "veth", "peer", "name", f"rpa{tag}b", "netns", str(holder.pid)],
                 ["ip", "addr", "add", f"{net}.1/24", "dev", host_if], ["ip", "link", "set", host_if, "up"],
                 ["nsenter", netns, "ip", "addr", "add", f"{net}.2/24", "dev", f"rpa{tag}b"],
                 ["nsenter", netns, "ip", "link", "set", f"rpa{tag}b", "up"],
                 ["nsenter", netns, "ip", "link", "set", "lo", "up"]]
        for cmd in setup:
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                pytest.skip(f"could not set up a network namespace ({' '.join(cmd)}: {r.stderr.strip()})")
            created = True  # the pair is ours to delete (never another run's of the same name)
        assert host_ipv4().get(host_if) == f"{net}.1", (host_ipv4(), subprocess.run(
            ["ip", "-br", "addr"], capture_output=True, text=True).stdout)
        yield f"{net}.1", f"{net}.2", ["nsenter", netns]
    finally:
        if created:
            subprocess.run(["ip", "link", "del", host_if], capture_output=True)  # both ends of the pair
        holder.kill()  # the namespace goes with its last process
        holder.wait(5)


class Peer:
    """A dds_peer.py process; its JSON status lines are kept in ``last``."""

    def __init__(self, mode: str, topic: str, profile: Path, discovery: str, domain: int, prefix=()):
        env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile), "ROS_DOMAIN_ID": str(domain),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([*prefix, sys.executable, str(PEER), mode, topic], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)
        self.last: dict = {}
        self.log: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stdout:
            self.log.append(line.rstrip())
            if line.startswith("{"):
                self.last = json.loads(line)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._t.join(2)


def _injector_profile(path: Path, own: str, address: str, domain: int, ports: list[int]) -> Path:
    """UDP bound to ``own`` only; announcements to ``address`` (well-known ports and ``ports``) and multicast."""
    peers = [f"<locator><udpv4><address>{address}</address></udpv4></locator>",
             f"<locator><udpv4><address>239.255.0.1</address><port>{7400 + 250 * domain}</port></udpv4></locator>"]
    peers += [f"<locator><udpv4><address>{address}</address><port>{p}</port></udpv4></locator>" for p in ports]
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors><transport_descriptor>
    <transport_id>ext</transport_id><type>UDPv4</type><maxInitialPeersRange>30</maxInitialPeersRange>
    <interfaceWhiteList><address>{own}</address></interfaceWhiteList>
  </transport_descriptor></transport_descriptors>
  <participant profile_name="injector" is_default_profile="true"><rtps>
    <userTransports><transport_id>ext</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
    <builtin><initialPeersList>{''.join(peers)}</initialPeersList></builtin>
  </rtps></participant>
</profiles>
""")
    return path


@pytest.mark.ros
@pytest.mark.slow
def test_a_publisher_off_the_allowed_interfaces_is_not_discovered(tmp_path, injector_net):
    ext, injector_addr, prefix = injector_net
    domain = RNG.randint(100, 160)
    topic = f"vps/vehicle/pose_inject_{RNG.getrandbits(32):08x}"
    old = tmp_path / "pre_issue10.xml"
    old.write_text(re.sub(r"\s*<interfaceWhiteList>.*?</interfaceWhiteList>", "", SHIPPED.read_text(), flags=re.S))
    opened = write_profile(ext, tmp_path / "opened.xml", template=SHIPPED)
    elsewhere = next((a for a in host_ipv4().values() if not a.startswith("127.") and a != ext), None)
    peers: dict[str, Peer] = {}
    try:
        peers["isolated"] = Peer("sub", topic, SHIPPED, "LOCALHOST", domain)
        peers["isolated_subnet"] = Peer("sub", topic, SHIPPED, "SUBNET", domain)
        peers["control"] = Peer("sub", topic, old, "LOCALHOST", domain)
        peers["opened"] = Peer("sub", topic, opened, "SUBNET", domain)
        if elsewhere:
            peers["opened_elsewhere"] = Peer(
                "sub", topic, write_profile(elsewhere, tmp_path / "elsewhere.xml", template=SHIPPED), "SUBNET", domain)
        assert wait_for(lambda: all(p.last for p in peers.values()), 60), {n: p.log for n, p in peers.items()}
        socks = {n: p.last["sockets"] for n, p in peers.items()}
        # Target every non-loopback port the isolated subscribers have open, too (a port scan).
        closed = [n for n in ("isolated", "isolated_subnet", "opened_elsewhere") if n in peers]
        scan = sorted({int(s.rsplit(":", 1)[1]) for n in closed for s in socks[n]
                       if not s.startswith(("127.", "239."))})
        inj = _injector_profile(tmp_path / "inj.xml", injector_addr, ext, domain, scan)
        peers["injector"] = Peer("pub", topic, inj, "SUBNET", domain, prefix)

        def received(name, n=20):
            return peers[name].last.get("count", 0) >= n

        assert wait_for(lambda: received("control") and received("opened"), DISCOVERY_TIMEOUT_S), \
            {n: (p.last, p.log[-3:]) for n, p in peers.items()}
        # The grace period: GRACE_S more seconds in which the injector demonstrably kept reaching
        # the control (20 more messages), so the isolated ones had every chance.
        t_ok, c_ok = time.monotonic(), peers["control"].last["count"]
        assert wait_for(lambda: time.monotonic() - t_ok > GRACE_S and received("control", c_ok + 20), GRACE_S + 60)
        final = {n: dict(p.last) for n, p in peers.items()}
    finally:
        for p in peers.values():
            p.stop()
    for name in closed:
        assert final[name]["publishers"] == 0 and final[name]["count"] == 0, (name, final)
    assert final["control"]["publishers"] == 1 and final["opened"]["publishers"] == 1
    # Measured, not assumed: what the shipped profile listens on.
    sub_socks = final["isolated_subnet"]["sockets"]
    assert sub_socks and all(s.startswith(("127.0.0.1:", "239.255.0.1:")) for s in sub_socks), sub_socks
    opened_socks = final["opened"]["sockets"]
    assert any(s.startswith(f"{ext}:") for s in opened_socks), opened_socks
    assert all(s.startswith(("127.0.0.1:", f"{ext}:", "239.255.0.1:")) for s in opened_socks), opened_socks
    # Every profile was loaded: Fast DDS reports a bad one on stderr and falls back to its defaults.
    for name, p in peers.items():
        assert not [x for x in p.log if "XMLPARSER" in x or "Error" in x], (name, p.log[:5])
    assert any(s.startswith(("0.0.0.0:", f"{ext}:")) for s in final["control"]["sockets"])
    # LOCALHOST (rmw adds an any-address unicast locator) leaves sockets off loopback; the scan above
    # sent them the injector's announcements too, and nothing was discovered through them.
    print("isolated (LOCALHOST) sockets:", final["isolated"]["sockets"], "scanned ports:", scan)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize(("pub_range", "sub_range"), [("LOCALHOST", "LOCALHOST"), ("SUBNET", "SUBNET"),
                                                      ("SUBNET", "LOCALHOST")])
def test_the_aircrafts_own_processes_still_find_each_other(pub_range, sub_range):
    domain = RNG.randint(100, 160)
    topic = f"vps/vehicle/pose_local_{RNG.getrandbits(32):08x}"
    pub = sub = None
    try:
        sub = Peer("sub", topic, SHIPPED, sub_range, domain)
        pub = Peer("pub", topic, SHIPPED, pub_range, domain)
        assert wait_for(lambda: sub.last.get("count", 0) >= 20, DISCOVERY_TIMEOUT_S), (sub.log[-3:], pub.log[-3:])
    finally:
        for p in (pub, sub):
            if p:
                p.stop()


def test_the_unit_carries_the_switch_closed_by_default_and_open_with_ground_station(tmp_path, capsys):
    import pwd

    from rpa_vision_bringup.deploy import main as deploy_main

    user = pwd.getpwuid(os.getuid()).pw_name
    os.environ["RPA_ROOT"] = str(HERE.parents[2])
    assert deploy_main(["install", "--user", user, "--dest", str(tmp_path / "a")]) == 0
    unit = (tmp_path / "a").read_text()
    assert "Environment=RPA_DDS_ALLOW=\n" in unit and "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in unit
    assert deploy_main(["install", "--user", user, "--dest", str(tmp_path / "b"), "--ground-station", " lo , lo"]) == 0
    unit = (tmp_path / "b").read_text()
    assert "Environment=RPA_DDS_ALLOW=lo,lo\n" in unit and "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET" in unit
    capsys.readouterr()
    bad = ["install", "--user", user, "--dest", str(tmp_path / "c"), "--ground-station", "10.255.255.0/30"]
    assert deploy_main(bad) == 2
    assert "matches no address of this host" in capsys.readouterr().err and not (tmp_path / "c").exists()
