"""One side of the DDS isolation test, in its own process (Fast DDS reads its XML profile once per process).

``python dds_peer.py pub TOPIC`` publishes std_msgs/String on TOPIC at 20 Hz until stopped.
``python dds_peer.py sub TOPIC`` prints one JSON line per second: the publishers the graph shows on
TOPIC and the messages received so far, and stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import sys
import time


def _sockets() -> list[str]:
    """Local ``address:port`` of this process's IPv4 UDP sockets (what ``ss -ulpn`` shows, read from /proc)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            cols = line.split()
            if cols[9] in inodes:
                addr_hex, port_hex = cols[1].split(":")
                addr = socket.inet_ntoa(struct.pack("<I", int(addr_hex, 16)))
                out.append(f"{addr}:{int(port_hex, 16)}")
    return sorted(out)


def main(argv: list[str]) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    mode, topic = argv[0], argv[1]
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.append(1))
    node = rclpy.create_node(f"dds_peer_{mode}")
    got = []
    if mode == "pub":
        pub = node.create_publisher(String, topic, 10)
        node.create_timer(0.05, lambda: pub.publish(String(data=f"injected {len(got)}")) or got.append(1))
    else:
        node.create_subscription(String, topic, lambda m: got.append(m.data), 10)
    t_report = 0.0
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() - t_report >= 1.0:
                t_report = time.monotonic()
                print(json.dumps({"mode": mode, "publishers": node.count_publishers(topic),
                                  "subscribers": node.count_subscribers(topic), "count": len(got),
                                  "sockets": _sockets()}), flush=True)
    except ExternalShutdownException:
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
