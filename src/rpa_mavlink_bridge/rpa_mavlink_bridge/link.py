"""The MAVLink 2 link to the autopilot (pymavlink for the protocol, no ROS).

One background thread looks after the transport: it opens it (and re-opens it
after a failure or a link loss), sends HEARTBEAT at a fixed rate, reads and decodes
what comes back, detects the autopilot by its heartbeat, and flushes what a stream
could not take at once. :meth:`MavlinkLink.send` packs and writes from the caller's
thread on the non-blocking transport, so a pose costs no thread hand-off and a
caller never waits on the link (the lock it shares with the thread is only ever held
for such non-blocking writes).

Failures of any kind are retried: an error while opening, reading or writing (an
``OSError``, ``termios.error`` for a path that is not a tty, or anything else) closes
the transport and re-opens it after a back-off that doubles from
``reconnect_period_s`` up to ``reconnect_max_period_s`` and resets once an autopilot
is heard again. Each error is counted by kind (``LinkStats.errors``, with the last
message of each kind in ``LinkStats.error_messages``) for the node to log once per
kind. A message that cannot be packed (a value beyond float32) is refused by
:meth:`MavlinkLink.send` (``False``, counted as ``tx_errors``), never raised. The thread
itself runs under :class:`rpa_common.workers.Worker`, so even a bug in it restarts it.

Protocol state lives in two pymavlink ``MAVLink`` objects of the MAVLink 2
``ardupilotmega`` dialect, one that only encodes (sequence numbers, outgoing
signatures; under the write lock) and one that only decodes (parser buffer,
incoming signature checks; link thread only), and nothing depends on pymavlink's
process-global ``MAVLINK20`` switch.

Transports are small stdlib classes rather than ``pymavlink.mavutil``'s: those print
to stdout, block in a TCP connect with retries, and need pyserial for serial ports,
which this workspace does not install. URLs follow mavutil's grammar::

    udpout:HOST:PORT     send to HOST:PORT (the autopilot or a router listens there)
    udpin:HOST:PORT      listen on HOST:PORT, reply to whoever last sent to us
    udp:HOST:PORT        same as udpin (mavutil's default direction)
    tcp:HOST:PORT        connect to a TCP server (e.g. SITL's tcp:127.0.0.1:5760)
    /dev/ttyAMA0         a serial port at the configured baud ("serial:" prefix and a
    /dev/ttyAMA0,921600  ",BAUD" suffix are accepted too)
"""

from __future__ import annotations

import collections
import contextlib
import errno
import hashlib
import math
import os
import select
import socket
import string
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError
from rpa_common.workers import Worker

MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197

_NOT_A_VEHICLE = frozenset({
    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_ADSB, mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ANTENNA_TRACKER,
    mavlink2.MAV_TYPE_FLARM, mavlink2.MAV_TYPE_SERVO, mavlink2.MAV_TYPE_ODID,
    mavlink2.MAV_TYPE_BATTERY, mavlink2.MAV_TYPE_CHARGING_STATION, mavlink2.MAV_TYPE_LOG,
    mavlink2.MAV_TYPE_OSD, mavlink2.MAV_TYPE_IMU, mavlink2.MAV_TYPE_GPS, mavlink2.MAV_TYPE_WINCH,
})
_SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink signing timestamps count 10 us from here
_UDP_MAX = 65535
_STREAM_PENDING_MAX = 64 * 1024


class TransportClosed(OSError):
    """The far end went away (TCP EOF, serial hang-up)."""


class _AutopilotTimeout(OSError):
    """The autopilot stopped sending heartbeats."""


# ---------------------------------------------------------------- URLs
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
    for prefix, kind in (("udpout:", "udpout"), ("udpin:", "udpin"), ("udp:", "udpin"), ("tcp:", "tcp")):
        if u.startswith(prefix):
            host, sep, port = u[len(prefix):].rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
                raise UserError(f"link URL '{url}': expected {prefix}HOST:PORT")
            if kind != "udpin" and int(port) == 0:
                raise UserError(f"link URL '{url}': port 0 is only valid for udpin")
            return Endpoint(kind, host=host, port=int(port))
    device = u.removeprefix("serial:")
    if device.startswith("/") or device.upper().startswith("COM"):
        if "," in device and not os.path.exists(device):
            device, _, b = device.rpartition(",")
            if not b.isdigit():
                raise UserError(f"link URL '{url}': baud after ',' must be a number")
            baud = int(b)
        if baud <= 0:
            raise UserError(f"link URL '{url}': baud must be positive")
        return Endpoint("serial", device=device, baud=baud)
    raise UserError(f"link URL '{url}' not understood; use udpout:HOST:PORT, udpin:HOST:PORT, "
                    "tcp:HOST:PORT or a serial device path such as /dev/ttyAMA0")


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key stored in ``path``.

    Accepted contents: exactly 32 raw bytes; 64 hexadecimal digits; or any other text,
    taken as a passphrase whose SHA-256 is the key (the MAVProxy / Mission Planner
    convention, so the same passphrase configures the autopilot).
    """
    p = Path(path).expanduser()
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise UserError(f"signing key file '{p}': {exc.strerror or exc}") from None
    if len(data) == 32:
        return data
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise UserError(f"signing key file '{p}': expected 32 raw bytes, 64 hex digits or a passphrase, "
                        f"got {len(data)} binary bytes") from None
    if not text:
        raise UserError(f"signing key file '{p}' is empty")
    if len(text) == 64 and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


# ---------------------------------------------------------------- transports
class _Transport:
    """Non-blocking byte pipe. ``read`` returns b"" when nothing is waiting."""

    stream = False

    def fileno(self) -> int:
        raise NotImplementedError

    def read(self) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> bool:
        """Queue ``data``; False when there is no peer to send to (nothing written)."""
        raise NotImplementedError

    def wants_write(self) -> bool:
        return False

    def flush(self) -> None:
        return None

    def close(self) -> None:
        raise NotImplementedError

    def local_address(self) -> tuple[str, int] | None:
        return None


class _Socket(_Transport):
    """What the socket transports share."""

    _sock: socket.socket

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def local_address(self) -> tuple[str, int] | None:
        return self._sock.getsockname()

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> bool:
        try:
            self._sock.sendto(data, addr)
        except (BlockingIOError, ConnectionRefusedError):
            return False
        except OSError as exc:
            if exc.errno in (errno.ENETUNREACH, errno.EHOSTUNREACH, errno.ENOBUFS):
                return False
            raise
        return True

    def _recvfrom(self) -> tuple[bytes, tuple[str, int] | None]:
        try:
            return self._sock.recvfrom(_UDP_MAX)
        except (BlockingIOError, ConnectionRefusedError):
            return b"", None
        except OSError as exc:
            if exc.errno in (errno.EINVAL, errno.ENOTCONN):  # udpout: not bound until the first send
                return b"", None
            raise


class _UdpOut(_Socket):
    def __init__(self, host: str, port: int) -> None:
        self._dest = (socket.gethostbyname(host), port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def read(self) -> bytes:
        return self._recvfrom()[0]

    def write(self, data: bytes) -> bool:
        return self._sendto(data, self._dest)


class _UdpIn(_Socket):
    def __init__(self, host: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self._peer: tuple[str, int] | None = None

    def read(self) -> bytes:
        data, addr = self._recvfrom()
        if addr is not None:
            self._peer = addr
        return data

    def write(self, data: bytes) -> bool:
        return self._peer is not None and self._sendto(data, self._peer)


class _Stream(_Transport):
    """Shared write buffering of byte streams (TCP, serial)."""

    stream = True

    def __init__(self) -> None:
        self._pending = bytearray()
        self.overflowed = 0

    def _raw_write(self, data: bytes | bytearray) -> int:
        raise NotImplementedError

    def write(self, data: bytes) -> bool:
        if len(self._pending) + len(data) > _STREAM_PENDING_MAX:
            self.overflowed += 1
            return False
        self._pending += data
        self.flush()
        return True

    def wants_write(self) -> bool:
        return bool(self._pending)

    def flush(self) -> None:
        while self._pending:
            try:
                n = self._raw_write(self._pending)
            except BlockingIOError:
                return
            if n <= 0:
                return
            del self._pending[:n]


class _Tcp(_Socket, _Stream):
    def __init__(self, host: str, port: int, timeout_s: float = 2.0) -> None:
        super().__init__()
        self._sock = socket.create_connection((host, port), timeout=timeout_s)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)

    def read(self) -> bytes:
        try:
            data = self._sock.recv(4096)
        except BlockingIOError:
            return b""
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise TransportClosed(str(exc)) from None
        if not data:
            raise TransportClosed("TCP connection closed by peer")
        return data

    def _raw_write(self, data: bytes | bytearray) -> int:
        try:
            return self._sock.send(data)
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise TransportClosed(str(exc)) from None


class _Serial(_Stream):
    """A raw 8N1 serial port through termios (no pyserial needed)."""

    def __init__(self, device: str, baud: int) -> None:
        import termios

        super().__init__()
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise UserError(f"serial baud {baud} is not supported by this system")
        self._fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            attrs = termios.tcgetattr(self._fd)
            iflag, oflag, cflag, lflag = attrs[0], attrs[1], attrs[2], attrs[3]
            iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
                       | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY)
            oflag &= ~termios.OPOST
            lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
            cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
            cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[0:4] = [iflag, oflag, cflag, lflag]
            attrs[4] = attrs[5] = speed
            attrs[6][termios.VMIN] = 0
            attrs[6][termios.VTIME] = 0
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        except Exception:
            os.close(self._fd)
            raise

    def fileno(self) -> int:
        return self._fd

    def read(self) -> bytes:
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                return b""
            raise TransportClosed(f"serial read: {exc.strerror}") from None
        if not data and self._hung_up():  # raw mode with VMIN 0 reads 0 bytes when idle, too
            raise TransportClosed("serial port hung up")
        return data

    def _hung_up(self) -> bool:
        p = select.poll()
        p.register(self._fd, select.POLLIN)
        return any(ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL) for _fd, ev in p.poll(0))

    def _raw_write(self, data: bytes | bytearray) -> int:
        try:
            return os.write(self._fd, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise TransportClosed(f"serial write: {exc.strerror}") from None

    def close(self) -> None:
        import termios

        with contextlib.suppress(OSError, termios.error):
            termios.tcflush(self._fd, termios.TCOFLUSH)  # else close() may wait for the output to drain
        os.close(self._fd)


def open_transport(ep: Endpoint) -> _Transport:
    """Open the transport of an endpoint (raises ``OSError`` when it cannot be opened)."""
    if ep.kind == "udpout":
        return _UdpOut(ep.host, ep.port)
    if ep.kind == "udpin":
        return _UdpIn(ep.host, ep.port)
    if ep.kind == "tcp":
        return _Tcp(ep.host, ep.port)
    return _Serial(ep.device, ep.baud)


# ---------------------------------------------------------------- the link
class LinkState(StrEnum):
    CLOSED = "closed"        # not started, or closed
    OPENING = "opening"      # the transport is not open (retrying every reconnect_period_s)
    WAITING = "waiting"      # transport open, no autopilot heartbeat seen yet
    CONNECTED = "connected"  # an autopilot heartbeat arrived within autopilot_timeout_s
    LOST = "lost"            # the autopilot went silent; the transport is being re-opened


@dataclass(frozen=True)
class LinkConfig:
    url: str
    baud: int = 921600
    system_id: int = 1
    component_id: int = MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
    heartbeat_rate_hz: float = 1.0
    autopilot_timeout_s: float = 3.0
    reconnect_period_s: float = 1.0
    reconnect_max_period_s: float = 5.0  # the back-off after repeated failures doubles up to this
    signing_key: bytes | None = None
    signing_link_id: int = 0
    autopilot_system_id: int = 0  # 0: lock onto the first autopilot heard
    rx_queue_size: int = 1024


@dataclass
class LinkStats:
    heartbeats_sent: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_no_peer: int = 0        # written while there was no one to send to (udpin before any packet)
    tx_dropped: int = 0        # not sent: transport closed, or a stream's buffer full
    rx_messages: int = 0       # decoded messages, all sources
    rx_bad: int = 0            # bad CRC / prefix / unknown framing
    rx_bad_signature: int = 0  # rejected by signature checks (wrong key, unsigned, replay)
    opens: int = 0
    open_failures: int = 0
    autopilot_losses: int = 0
    autopilot_heartbeats: int = 0  # HEARTBEATs received from the autopilot being followed
    tx_errors: int = 0         # messages that could not be packed (e.g. a value beyond float32): refused
    thread_restarts: int = 0   # the link thread raised and was restarted
    errors: dict[str, int] = field(default_factory=dict)  # link errors by kind ("OSError", "termios.error")
    error_messages: dict[str, str] = field(default_factory=dict)  # the last message of each kind


def error_kind(exc: BaseException) -> str:
    """``OSError``, ``TransportClosed``, ``termios.error``: the class, with its module unless builtin."""
    t = type(exc)
    return t.__name__ if t.__module__ in ("builtins", __name__) else f"{t.__module__}.{t.__name__}"


@dataclass(frozen=True)
class Autopilot:
    system_id: int
    component_id: int
    heartbeat: object  # the latest pymavlink HEARTBEAT message
    last_heartbeat_mono: float


@dataclass
class _Shared:
    state: LinkState = LinkState.CLOSED
    autopilot: Autopilot | None = None
    generation: int = 0  # +1 each time an autopilot is (re)detected
    last_error: str = ""
    local_address: tuple[str, int] | None = None
    stats: LinkStats = field(default_factory=LinkStats)


class MavlinkLink:
    """A MAVLink 2 endpoint with identity, heartbeat, autopilot detection and reconnect."""

    def __init__(self, config: LinkConfig, clock: Callable[[], float] = time.monotonic) -> None:
        if not 1 <= config.system_id <= 255:
            raise UserError(f"system_id {config.system_id} must be 1..255")
        if not 1 <= config.component_id <= 255:
            raise UserError(f"component_id {config.component_id} must be 1..255")
        if config.signing_key is not None and len(config.signing_key) != 32:
            raise UserError("the MAVLink 2 signing key must be 32 bytes")
        self.config = config
        self.endpoint = parse_url(config.url, config.baud)
        self._clock = clock
        self._lock = threading.Lock()     # guards _shared (state, counters)
        self._io_lock = threading.Lock()  # guards _transport and the encoder; held only for non-blocking writes
        self._shared = _Shared()
        self._transport: _Transport | None = None
        self._rx: collections.deque = collections.deque(maxlen=config.rx_queue_size)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._worker: Worker | None = None
        self._failures = 0  # consecutive open/transport failures, for the back-off
        self._enc = self._new_mav(for_decoding=False)

    # ------------------------------------------------------------ public API
    def start(self) -> MavlinkLink:
        if self._worker is None:
            self._set(state=LinkState.OPENING)
            cfg = self.config
            self._worker = Worker("mavlink-link", lambda _stop: self._run(), on_error=self._on_thread_error,
                                  backoff_s=cfg.reconnect_period_s,
                                  max_backoff_s=max(cfg.reconnect_period_s, cfg.reconnect_max_period_s),
                                  stop=self._stop).start()
        return self

    @property
    def thread_alive(self) -> bool:
        return self._worker is not None and self._worker.alive

    def close(self) -> None:
        self._stop.set()
        self._wake()
        if self._worker is not None:
            self._worker.stop(5.0)
            self._worker = None
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1
        self._set(state=LinkState.CLOSED)

    def send(self, msg: object) -> bool:
        """Pack and write a pymavlink message now, from the caller's thread; never blocks.

        The transport is non-blocking: a UDP datagram goes out at once; on a stream
        (TCP, serial) the bytes are appended to its buffer and what the kernel does
        not take at once is flushed by the link thread. Returns False (and counts
        ``tx_dropped``) when the transport is not open or a stream's buffer is full.
        """
        try:
            with self._io_lock:
                t = self._transport
                if t is None:
                    self._count("tx_dropped")
                    return False
                ok = self._write(t, msg)
                pending = t.wants_write()
        except Exception as exc:  # a message that cannot be packed, or a transport that failed: never raise
            self._record_error(exc, "send")
            self._count("tx_errors")
            return False
        if pending:
            self._wake()  # let the link thread wait for the stream to drain
        return ok

    def drain_received(self) -> list[tuple[float, object]]:
        """Messages from the autopilot's system since the last call, as ``(monotonic_s, msg)``."""
        out = []
        while True:
            try:
                out.append(self._rx.popleft())
            except IndexError:
                return out

    @property
    def state(self) -> LinkState:
        return self._shared.state

    @property
    def autopilot(self) -> Autopilot | None:
        return self._shared.autopilot

    @property
    def connected(self) -> bool:
        return self._shared.state == LinkState.CONNECTED

    @property
    def generation(self) -> int:
        return self._shared.generation

    @property
    def last_error(self) -> str:
        return self._shared.last_error

    @property
    def local_address(self) -> tuple[str, int] | None:
        return self._shared.local_address

    def stats(self) -> LinkStats:
        with self._lock:
            st = self._shared.stats
            return replace(st, errors=dict(st.errors), error_messages=dict(st.error_messages))

    def snapshot(self) -> tuple[LinkState, Autopilot | None, int]:
        """``(state, autopilot, generation)`` read together (they change together)."""
        with self._lock:
            sh = self._shared
            return sh.state, sh.autopilot, sh.generation

    def heartbeat_age_s(self) -> float:
        ap = self._shared.autopilot
        return math.nan if ap is None else self._clock() - ap.last_heartbeat_mono

    # ------------------------------------------------------------ internals
    def _set(self, **kw: object) -> None:
        with self._lock:
            for k, v in kw.items():
                setattr(self._shared, k, v)

    def _record_error(self, exc: BaseException, where: str) -> str:
        kind = error_kind(exc)
        message = f"{where}: {kind}: {exc}"
        with self._lock:
            st = self._shared.stats
            st.errors[kind] = st.errors.get(kind, 0) + 1
            st.error_messages[kind] = message
        return message

    def _on_thread_error(self, exc: BaseException, restarts: int) -> None:
        """The link thread raised past its own handling (a bug): count it; the Worker restarts it."""
        message = self._record_error(exc, "link thread")
        self._close_transport()
        with self._lock:
            self._shared.stats.thread_restarts += 1
            self._link_down_locked(message)

    def _link_down_locked(self, why: object) -> None:
        """The transport is gone (caller holds ``_lock``): an autopilot we had is lost (counted, LOST);
        without one we are back to OPENING, unless already LOST."""
        sh = self._shared
        if sh.autopilot is not None:
            sh.stats.autopilot_losses += 1
            sh.state = LinkState.LOST
        elif sh.state != LinkState.LOST:
            sh.state = LinkState.OPENING
        sh.autopilot = None
        sh.last_error = f"{self.endpoint}: {why}"

    def _backoff_s(self) -> float:
        """The wait before the next open: doubles with each consecutive failure, up to the maximum."""
        cfg = self.config
        top = max(cfg.reconnect_period_s, cfg.reconnect_max_period_s)
        return min(top, cfg.reconnect_period_s * 2.0 ** max(0, min(self._failures - 1, 30)))

    def _count(self, name: str, n: int = 1) -> None:
        with self._lock:
            setattr(self._shared.stats, name, getattr(self._shared.stats, name) + n)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):  # pipe full (already awake) or closed
            os.write(self._wake_w, b"x")

    def _new_mav(self, for_decoding: bool) -> mavlink2.MAVLink:
        mav = mavlink2.MAVLink(None, srcSystem=self.config.system_id, srcComponent=self.config.component_id)
        mav.robust_parsing = True
        key = self.config.signing_key
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.link_id = self.config.signing_link_id
            mav.signing.timestamp = self._signing_now()
            if for_decoding:
                # Accept only signed packets, except RADIO_STATUS that telemetry radios inject unsigned.
                mav.signing.allow_unsigned_callback = (
                    lambda _mav, msg_id: msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS)
            else:
                mav.signing.sign_outgoing = True
        return mav

    @staticmethod
    def _signing_now() -> int:
        return int((max(time.time(), _SIGNING_EPOCH_S) - _SIGNING_EPOCH_S) * 100_000)

    def _pack(self, msg: object) -> bytes:
        enc = self._enc
        if self.config.signing_key is not None:
            # Follow the wall clock, so a restarted peer never sees timestamps from the past.
            enc.signing.timestamp = max(enc.signing.timestamp, self._signing_now())
        buf = msg.pack(enc)  # type: ignore[attr-defined]
        enc.seq = (enc.seq + 1) % 256
        return buf

    def _write(self, transport: _Transport, msg: object) -> bool:
        """Pack and write under ``_io_lock`` (held by the caller)."""
        buf = self._pack(msg)
        if transport.write(buf):
            with self._lock:
                self._shared.stats.tx_messages += 1
                self._shared.stats.tx_bytes += len(buf)
            return True
        self._count("tx_dropped" if transport.stream else "tx_no_peer")
        return False

    def _heartbeat(self) -> object:
        return mavlink2.MAVLink_heartbeat_message(
            type=mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=mavlink2.MAV_AUTOPILOT_INVALID,
            base_mode=0, custom_mode=0, system_status=mavlink2.MAV_STATE_ACTIVE, mavlink_version=3)

    def _open(self) -> _Transport | None:
        try:
            t = open_transport(self.endpoint)  # may block (TCP connect): no lock is held here
        except Exception as exc:  # OSError, termios.error (not a tty), UserError (baud), anything: retried
            self._record_error(exc, "open")
            self._failures += 1
            with self._lock:
                sh = self._shared
                sh.stats.open_failures += 1
                sh.last_error = f"cannot open {self.endpoint}: {exc}"
                if sh.state != LinkState.LOST:
                    sh.state = LinkState.OPENING
            return None
        with self._io_lock:
            self._transport = t
        with self._lock:
            sh = self._shared
            sh.stats.opens += 1
            sh.local_address = t.local_address()
            if sh.state != LinkState.LOST:
                sh.state = LinkState.WAITING
        return t

    def _close_transport(self) -> None:
        with self._io_lock:
            t, self._transport = self._transport, None
        if t is not None:  # closed outside the lock: nobody else can reach it any more
            with contextlib.suppress(OSError):
                t.close()

    def _run(self) -> None:
        period = 1.0 / self.config.heartbeat_rate_hz
        transport: _Transport | None = None
        dec = self._new_mav(for_decoding=True)
        next_hb = self._clock()
        next_open = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            if transport is None:
                if now < next_open:
                    self._wait([self._wake_r], next_open - now)
                    self._drain_wake()
                    continue
                transport = self._open()
                if transport is None:
                    next_open = self._clock() + self._backoff_s()
                    continue
                dec = self._new_mav(for_decoding=True)
                next_hb = now
            try:
                if now >= next_hb:
                    with self._io_lock:
                        self._write(transport, self._heartbeat())
                    self._count("heartbeats_sent")
                    next_hb += period
                    if next_hb < now:  # fell behind (suspended process): do not burst
                        next_hb = now + period
                timeout = max(0.0, min(next_hb, self._autopilot_deadline()) - self._clock())
                readable = self._wait([transport.fileno(), self._wake_r], min(timeout, 0.25),
                                      transport.fileno() if transport.wants_write() else None)
                if self._wake_r in readable:
                    self._drain_wake()
                if transport.fileno() in readable:
                    self._read(transport, dec)
                if transport.wants_write():
                    with self._io_lock:
                        transport.flush()
                if self._autopilot_timed_out():
                    raise _AutopilotTimeout(f"no autopilot heartbeat for {self.config.autopilot_timeout_s:g} s")
            except Exception as exc:  # TransportClosed, any OSError, termios.error, anything else: retried
                timed_out = isinstance(exc, _AutopilotTimeout)
                if not timed_out:
                    self._record_error(exc, "link")
                    self._failures += 1
                self._close_transport()
                transport = None
                with self._lock:
                    self._link_down_locked(exc)
                # After a silent autopilot re-open at once; after a transport error back off.
                next_open = self._clock() + (0.0 if timed_out else self._backoff_s())
        self._close_transport()
        self._set(autopilot=None)

    def _wait(self, fds: list[int], timeout: float, write_fd: int | None = None) -> list[int]:
        try:
            r, _w, _x = select.select(fds, [write_fd] if write_fd is not None else [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return []
        return r

    def _drain_wake(self) -> None:
        with contextlib.suppress(OSError):
            while os.read(self._wake_r, 4096):
                pass

    def _autopilot_deadline(self) -> float:
        ap = self._shared.autopilot
        return math.inf if ap is None else ap.last_heartbeat_mono + self.config.autopilot_timeout_s

    def _autopilot_timed_out(self) -> bool:
        return self._clock() > self._autopilot_deadline()

    def _read(self, transport: _Transport, dec: mavlink2.MAVLink) -> None:
        for _ in range(64):  # bounded, so a flood cannot starve the writer
            data = transport.read()
            if not data:
                return
            msgs = dec.parse_buffer(data) or []
            for m in msgs:
                self._handle(m)

    def _handle(self, m: object) -> None:
        mtype = m.get_type()  # type: ignore[attr-defined]
        if mtype == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            self._count("rx_bad_signature" if "signature" in reason.lower() else "rx_bad")
            return
        self._count("rx_messages")
        src_sys, src_comp = m.get_srcSystem(), m.get_srcComponent()  # type: ignore[attr-defined]
        now = self._clock()
        with self._lock:
            sh = self._shared
            ap = sh.autopilot
            if (mtype == "HEARTBEAT" and self._is_autopilot(m, src_sys, ap)
                    and (ap is None or ap.component_id == src_comp)):
                sh.autopilot = Autopilot(src_sys, src_comp, m, now)
                if ap is None:  # the heartbeat's content is in place before the state says connected
                    sh.generation += 1
                    sh.state = LinkState.CONNECTED
                    self._failures = 0
                sh.stats.autopilot_heartbeats += 1
                ap = sh.autopilot
        if ap is not None and src_sys == ap.system_id:
            self._rx.append((now, m))

    def _is_autopilot(self, m: object, src_sys: int, ap: Autopilot | None) -> bool:
        if getattr(m, "autopilot", mavlink2.MAV_AUTOPILOT_INVALID) == mavlink2.MAV_AUTOPILOT_INVALID:
            return False
        if getattr(m, "type", None) in _NOT_A_VEHICLE:
            return False
        want = self.config.autopilot_system_id or (ap.system_id if ap is not None else 0)
        return want in (0, src_sys)
