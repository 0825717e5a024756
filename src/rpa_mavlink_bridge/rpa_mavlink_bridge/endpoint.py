"""Link URLs: parsed into an :class:`Endpoint` (no I/O here).

The grammar is ``pymavlink.mavutil``'s::

    udpout:HOST:PORT     send to HOST:PORT (the autopilot or a router listens there)
    udpin:HOST:PORT      listen on HOST:PORT, reply to the autopilot once it is heard
    udp:HOST:PORT        same as udpin (mavutil's default direction)
    tcp:HOST:PORT        connect to a TCP server (e.g. SITL's tcp:127.0.0.1:5760)
    /dev/ttyAMA0         a serial port at the configured baud ("serial:" prefix and a
    /dev/ttyAMA0,921600  ",BAUD" suffix are accepted too)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from rpa_common.errors import UserError

_NETWORK_PREFIXES = (("udpout:", "udpout"), ("udpin:", "udpin"), ("udp:", "udpin"), ("tcp:", "tcp"))


@dataclass(frozen=True)
class Endpoint:
    kind: str  # "udpout", "udpin", "tcp" or "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}@{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str, baud: int = 921600) -> Endpoint:
    """Parse a link URL (see the module docstring); raise :class:`UserError` if malformed."""
    u = url.strip()
    for prefix, kind in _NETWORK_PREFIXES:
        if u.startswith(prefix):
            return _network(url, prefix, kind, u[len(prefix):])
    device = u.removeprefix("serial:")
    if device.startswith("/") or device.upper().startswith("COM"):
        return _serial(url, device, baud)
    raise UserError(f"link URL '{url}' not understood; use udpout:HOST:PORT, udpin:HOST:PORT, "
                    "tcp:HOST:PORT or a serial device path such as /dev/ttyAMA0")


def _network(url: str, prefix: str, kind: str, rest: str) -> Endpoint:
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserError(f"link URL '{url}': expected {prefix}HOST:PORT")
    if kind != "udpin" and int(port) == 0:
        raise UserError(f"link URL '{url}': port 0 is only valid for udpin")
    return Endpoint(kind, host=host, port=int(port))


def _serial(url: str, device: str, baud: int) -> Endpoint:
    if "," in device and not os.path.exists(device):
        device, _, b = device.rpartition(",")
        if not b.isdigit():
            raise UserError(f"link URL '{url}': baud after ',' must be a number")
        baud = int(b)
    if baud <= 0:
        raise UserError(f"link URL '{url}': baud must be positive")
    return Endpoint("serial", device=device, baud=baud)


_ANY_ADDRESS = frozenset({"0.0.0.0", "::", "*"})


def exposure_warning(ep: Endpoint) -> str:
    """A warning for a udpin endpoint that listens on every interface (``udpin:0.0.0.0:PORT``), else ""."""
    if ep.kind != "udpin" or ep.host not in _ANY_ADDRESS:
        return ""
    return (f"{ep} listens on every network interface: any host on any network this computer is on can "
            f"reach the link (and, while signing is off, take it before the autopilot does); prefer "
            f"udpin:127.0.0.1:{ep.port} or the one interface the autopilot is on, and signing_key_file")
