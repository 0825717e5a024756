"""Benchmark of rpa_mavlink_bridge: pose-in -> datagram-out latency, and the rate cap under 100 Hz input.

    ./rpa bench mavlink_bridge [--quick] [--no-plot]

A pymavlink "autopilot" runs in its own process on loopback UDP: it sends HEARTBEAT,
timestamps every datagram as it arrives (CLOCK_MONOTONIC, shared by all processes)
and decodes it only afterwards. Three paths feed it, in the same run:

  A  baseline: pymavlink pack + sendto straight from this process (what any sender pays);
  B  bridge core: VisionBridge.process + MavlinkLink.send (checks, frames, covariance, pack, send);
     A and B alternate tick by tick, so both see the same machine noise;
  C  bridge_node: a PoseWithCovarianceStamped published here, through DDS, to the real
     node in its own process, out to the peer. Also the cap run: 100 Hz input for 60 s
     (10 s with --quick) against the default 30 Hz cap, checked against the node's
     own diagnostics for drops other than the cap.

Goal: p99 <= 2 ms for the bridge's own path (B). Prints a table, writes
bench_results/mavlink_bridge.json and a PNG (latency CDFs, output rate over time).
The machine is a shared 2-core box with other jobs running, so numbers are noisy.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import random
import socket
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "bench_results" / "mavlink_bridge.json"
PNG = OUT.with_suffix(".png")
CAP_HZ = 30.0
INPUT_HZ = 100.0


# ---------------------------------------------------------------- the autopilot process
def autopilot_peer(port_q: mp.Queue, result_q: mp.Queue, stop: mp.Event) -> None:
    """Bound UDP socket: heartbeat at 2 Hz to whoever sent last, record (t_recv_ns, datagram)."""
    import gc

    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    gc.disable()  # a collection of the growing record list would delay the timestamps it takes

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5,
                                            mavlink2.MAV_STATE_STANDBY, 3)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    port_q.put(sock.getsockname()[1])
    raw: list[tuple[int, bytes]] = []
    peer = None
    next_hb = 0.0
    while not stop.is_set():
        now = time.monotonic()
        if peer is not None and now >= next_hb:
            sock.sendto(hb.pack(mav), peer)
            mav.seq = (mav.seq + 1) % 256
            next_hb = now + 0.5
        try:
            data, peer = sock.recvfrom(65535)
        except TimeoutError:
            continue
        raw.append((time.monotonic_ns(), data))
    dec = mavlink2.MAVLink(None)
    dec.robust_parsing = True
    out = []
    for t, data in raw:
        for m in dec.parse_buffer(data) or []:
            if m.get_type() == "VISION_POSITION_ESTIMATE":
                out.append((t, int(m.usec), int(m.get_srcComponent())))
    result_q.put(out)


class Peer:
    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._port_q, self._result_q, self._stop = ctx.Queue(), ctx.Queue(), ctx.Event()
        self._proc = ctx.Process(target=autopilot_peer, args=(self._port_q, self._result_q, self._stop), daemon=True)
        self._proc.start()
        self.port = self._port_q.get(timeout=60)

    def finish(self) -> list[tuple[int, int, int]]:
        self._stop.set()
        out = self._result_q.get(timeout=60)
        self._proc.join(10)
        return out


# ---------------------------------------------------------------- statistics
def stats_ms(lat_ns: list[int]) -> dict:
    if not lat_ns:
        return {"n": 0}
    ms = sorted(x / 1e6 for x in lat_ns)
    n = len(ms)

    def q(p: float) -> float:
        return ms[min(n - 1, max(0, math.ceil(p * n) - 1))]

    return {"n": n, "median_ms": statistics.median(ms), "p90_ms": q(0.90), "p99_ms": q(0.99), "max_ms": ms[-1]}


def paced(rate_hz: float, n: int):
    """Yield i at an absolute schedule of rate_hz (no drift from loop overhead)."""
    t0 = time.monotonic()
    for i in range(n):
        delay = t0 + i / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        yield i


# ---------------------------------------------------------------- A and B, interleaved
def run_direct(port: int, n: int, rate_hz: float) -> tuple[dict[int, int], dict[int, int], dict]:
    """A and B take turns, tick by tick, so both see the same machine noise.

    A: pymavlink pack + sendto from this thread (component 100).
    B: VisionBridge.process + messages.vision_position_estimate + MavlinkLink.send (component 101).
    """
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from rpa_mavlink_bridge import messages
    from rpa_mavlink_bridge.bridge import BridgeConfig, PoseSample, VisionBridge
    from rpa_mavlink_bridge.link import LinkConfig, MavlinkLink

    link = MavlinkLink(LinkConfig(url=f"udpout:127.0.0.1:{port}", component_id=101)).start()
    deadline = time.monotonic() + 10
    while not link.connected and time.monotonic() < deadline:
        time.sleep(0.01)
    if not link.connected:
        raise SystemExit("bench: the core link never saw the peer's heartbeat")
    bridge = VisionBridge(BridgeConfig(rate_cap_hz=1e6))  # the cap is the node run's business
    cov = tuple(0.01 if i in (0, 7, 14) else (1e-3 if i in (21, 28, 35) else 0.0) for i in range(36))
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent_a: dict[int, int] = {}
    sent_b: dict[int, int] = {}
    for i in paced(rate_hz, 2 * n):
        if i % 2 == 0:  # A
            usec = 1_000_000 + i
            t = time.monotonic_ns()
            msg = mavlink2.MAVLink_vision_position_estimate_message(usec, 2.0, 1.0, -3.0, 0.0, 0.0, 1.57,
                                                                    [0.01] * 21, 0)
            sock.sendto(msg.pack(mav), ("127.0.0.1", port))
            mav.seq = (mav.seq + 1) % 256
            sent_a[usec] = t
        else:           # B
            t = time.monotonic_ns()
            stamp = time.time_ns()
            d = bridge.process(PoseSample(stamp, "map", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), cov), stamp,
                               t / 1e9, link.connected)
            if d.position is not None and link.send(messages.vision_position_estimate(d.position)):
                sent_b[d.position.usec] = t
    time.sleep(0.2)
    st = link.stats()
    link.close()
    sock.close()
    return sent_a, sent_b, dict(bridge.counters) | {"link_tx_dropped": st.tx_dropped}


# ---------------------------------------------------------------- C: bridge_node through ROS
def run_node(port: int, duration_s: float) -> tuple[dict[int, int], dict, dict]:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rpa_common.qos import RELIABLE_QOS
    from rpa_common.testing import node_process, ros_context, wait_for

    from rpa_interfaces.msg import AutopilotState

    diag: dict[str, str] = {}
    connected = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("mavlink_bridge"):
                diag.clear()
                diag.update({kv.key: kv.value for kv in st.values})
                diag["_stamp"] = str(time.monotonic())

    params = {"url": f"udpout:127.0.0.1:{port}", "rate_cap_hz": CAP_HZ}
    sent: dict[int, int] = {}
    with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as proc, ros_context("bench_mb") as node:
        pub = node.create_publisher(PoseWithCovarianceStamped, "vps/vehicle/pose_cov", RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
        node.create_subscription(AutopilotState, "autopilot/state", lambda m: connected.append(m.connected),
                                 RELIABLE_QOS)
        if not wait_for(lambda: pub.get_subscription_count() > 0 and any(connected), 30):
            raise SystemExit("bench: bridge_node never came up:\n" + "\n".join(proc.output_lines))
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = "map"
        msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.0, 2.0, 3.0
        msg.pose.pose.orientation.w = 1.0
        msg.pose.covariance = [0.01 if i in (0, 7, 14) else (1e-3 if i in (21, 28, 35) else 0.0) for i in range(36)]
        n = int(duration_s * INPUT_HZ)
        t_start = time.monotonic()
        for i in paced(INPUT_HZ, n):
            now_ns = node.get_clock().now().nanoseconds
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
            sent[now_ns // 1000] = time.monotonic_ns()
            pub.publish(msg)
            if i and i % int(10 * INPUT_HZ) == 0:
                print(f"  node run: {i / INPUT_HZ:.0f} / {duration_s:.0f} s", flush=True)
        elapsed = time.monotonic() - t_start
        t_end = time.monotonic()
        wait_for(lambda: float(diag.get("_stamp", 0)) > t_end + 0.5, 5)  # a diagnostics update after the run
        wait_for(lambda: int(diag.get("received", 0)) >= n, 3)            # (if DDS still had some in flight)
        diag_final = dict(diag)
    return sent, diag_final, {"published": n, "publish_span_s": elapsed}


def match(sent: dict[int, int], received: list[tuple[int, int, int]], component: int) -> tuple[list[int], list]:
    got = [(t, u) for t, u, c in received if c == component and u in sent]
    return [t - sent[u] for t, u in got], got


def windows(times_ns: list[int], width_s: float = 1.0) -> list[int]:
    """Count of sends in every 1 s window starting at each send (the tightest windows)."""
    ts = sorted(times_ns)
    out, j = [], 0
    for i, t in enumerate(ts):
        while j < len(ts) and ts[j] < t + width_s * 1e9:
            j += 1
        out.append(j - i)
    return out


def plot(path: Path, lat: dict[str, list[int]], node_times: list[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, xs in lat.items():
        if xs:
            ms = sorted(x / 1e6 for x in xs)
            a.plot(ms, [(i + 1) / len(ms) for i in range(len(ms))], label=name)
    a.axvline(2.0, color="k", ls="--", lw=0.8, label="goal p99 2 ms")
    a.set_xscale("log")
    a.set_xlabel("pose in -> datagram out (ms)")
    a.set_ylabel("fraction of poses")
    a.set_title("latency CDF")
    a.legend(fontsize=8)
    if node_times:
        t0 = min(node_times)
        secs = [int((t - t0) / 1e9) for t in node_times]
        counts = [secs.count(s) for s in range(max(secs) + 1)]
        b.step(range(len(counts)), counts, where="post", label="VISION_POSITION_ESTIMATE / s")
        b.axhline(CAP_HZ, color="r", ls="--", lw=0.8, label=f"cap {CAP_HZ:g} Hz")
        b.set_ylim(0, CAP_HZ * 1.5)
    b.set_xlabel("time (s)")
    b.set_ylabel("messages per second")
    b.set_title(f"{INPUT_HZ:g} Hz input through bridge_node")
    b.legend(fontsize=8)
    fig.suptitle("rpa_mavlink_bridge (shared noisy 2-core machine)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 200)))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    n_lat = 200 if quick else 1000
    lat_hz = 50.0
    node_s = 10.0 if quick else 60.0
    print(f"mavlink_bridge benchmark ({'quick' if quick else 'full'}): latency {n_lat} poses per path, A and B "
          f"alternating at {lat_hz:g} Hz; {INPUT_HZ:g} Hz into bridge_node for {node_s:g} s; shared noisy 2-core "
          "machine", flush=True)
    peer = Peer()
    print("A baseline (pymavlink pack + sendto) and B (bridge core + link), interleaved ...", flush=True)
    sent_a, sent_b, core_counters = run_direct(peer.port, n_lat, lat_hz)
    print(f"C bridge_node, {INPUT_HZ:g} Hz for {node_s:g} s ...", flush=True)
    sent_c, node_diag, node_run = run_node(peer.port, node_s)
    time.sleep(0.3)
    received = peer.finish()

    lat_a, _ = match(sent_a, received, 100)
    lat_b, _ = match(sent_b, received, 101)
    lat_c, got_c = match(sent_c, received, 197)
    res = {"A pymavlink pack+sendto (baseline)": stats_ms(lat_a), "B bridge core + link": stats_ms(lat_b),
           "C bridge_node via DDS": stats_ms(lat_c)}
    base = res["A pymavlink pack+sendto (baseline)"].get("median_ms") or math.nan

    times_c = [t for t, _u in got_c]
    win = windows(times_c)
    gaps_ms = [(b - a) / 1e6 for a, b in zip(sorted(times_c), sorted(times_c)[1:], strict=False)]
    span_s = (max(times_c) - min(times_c)) / 1e9 if len(times_c) > 1 else math.nan
    counters = {k: int(v) for k, v in node_diag.items() if v.lstrip("-").isdigit()}
    unexpected = {k: v for k, v in counters.items() if k.startswith("dropped_") and k != "dropped_rate_cap" and v}
    cap = {
        "published": node_run["published"], "publish_span_s": node_run["publish_span_s"],
        "node_received": counters.get("received", -1), "node_sent": counters.get("sent", -1),
        "dropped_rate_cap": counters.get("dropped_rate_cap", 0), "unexpected_drops": unexpected,
        "link_tx_dropped": counters.get("link_tx_dropped", -1), "peer_received": len(times_c),
        "mean_rate_hz": (len(times_c) - 1) / span_s if span_s > 0 else math.nan,
        "max_in_any_1s_window": max(win) if win else 0, "max_gap_ms": max(gaps_ms) if gaps_ms else math.nan,
        "min_gap_ms": min(gaps_ms) if gaps_ms else math.nan,
    }
    cap_ok = (cap["max_in_any_1s_window"] <= CAP_HZ + 1.5 and not unexpected and cap["link_tx_dropped"] == 0
              and cap["node_received"] == cap["published"] and cap["node_sent"] == cap["peer_received"])

    print(f"\n{'latency, pose in -> datagram out':38s} {'n':>5s} {'median ms':>10s} {'p90 ms':>8s} {'p99 ms':>8s} "
          f"{'max ms':>8s} {'x base':>7s}")
    print("-" * 92)
    for name, st in res.items():
        if st["n"]:
            print(f"{name:38s} {st['n']:5d} {st['median_ms']:10.3f} {st['p90_ms']:8.3f} {st['p99_ms']:8.3f} "
                  f"{st['max_ms']:8.3f} {st['median_ms'] / base:7.1f}")
    goal = res["B bridge core + link"].get("p99_ms", math.inf) <= 2.0
    base_p99 = res["A pymavlink pack+sendto (baseline)"].get("p99_ms", math.nan)
    load = os.getloadavg()
    print(f"goal p99 <= 2 ms on the bridge's own path (B): {'met' if goal else 'NOT met'}; the baseline's own p99 "
          f"in this run: {base_p99:.2f} ms; load average {load[0]:.2f} on {os.cpu_count()} cores")
    print(f"\n{INPUT_HZ:g} Hz into bridge_node for {node_run['publish_span_s']:.1f} s (cap {CAP_HZ:g} Hz):")
    print(f"  published {cap['published']}, node received {cap['node_received']}, sent {cap['node_sent']}, "
          f"peer got {cap['peer_received']}; dropped by the cap {cap['dropped_rate_cap']}, "
          f"other drops {unexpected or 'none'}, link tx dropped {cap['link_tx_dropped']}")
    print(f"  output {cap['mean_rate_hz']:.2f} Hz mean, at most {cap['max_in_any_1s_window']} in any 1 s window, "
          f"gaps {cap['min_gap_ms']:.1f} .. {cap['max_gap_ms']:.1f} ms -> {'cap holds' if cap_ok else 'CHECK FAILED'}")
    print("  (machine shared with other jobs: latency tails are noisy)")

    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({
        "quick": quick, "machine": f"shared, {os.cpu_count()} cores, load average {load[0]:.2f}",
        "latency": res, "baseline_median_ms": base,
        "goal_p99_ms": 2.0, "goal_met_core": goal, "cap_run": cap, "cap_ok": cap_ok,
        "core_counters": core_counters, "node_diagnostics": node_diag,
    }, indent=2, default=str))
    print(f"\nwrote {OUT.relative_to(ROOT)}")
    if "--no-plot" not in argv:
        plot(PNG, {"A baseline": lat_a, "B core": lat_b, "C node (DDS)": lat_c}, times_c)
        print(f"wrote {PNG.relative_to(ROOT)}")
    return 0 if cap_ok else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
