"""Non-blocking byte pipes to the autopilot: UDP (out and in), TCP and a serial port.

Small stdlib classes rather than ``pymavlink.mavutil``'s: those print to stdout, block
in a TCP connect with retries, and need pyserial for serial ports, which this workspace
does not install. Nothing here knows MAVLink.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket

from rpa_common.errors import UserError

from rpa_mavlink_bridge.endpoint import Endpoint

_UDP_MAX = 65535
_STREAM_PENDING_MAX = 64 * 1024


class TransportClosed(OSError):
    """The far end went away (TCP EOF, serial hang-up)."""


class PortInUse(OSError):
    """udpin: another socket (another bridge, a listener) already holds the port."""


Address = tuple[str, int]


class Transport:
    """Non-blocking byte pipe. ``read`` returns b"" when nothing is waiting.

    A datagram transport (UDP) also says where each datagram came from (:meth:`read_from`);
    a stream (TCP, serial) has one far end by construction and says None.
    """

    stream = False
    datagram = False

    def fileno(self) -> int:
        raise NotImplementedError

    def read(self) -> bytes:
        return self.read_from()[0]

    def read_from(self) -> tuple[bytes, Address | None]:
        """One read (a whole datagram on UDP) and its source address (None on a stream)."""
        return self.read(), None

    def lock(self, peer: Address) -> None:
        """Reply to ``peer`` from now on (udpin; the others have a fixed far end)."""
        return None

    def write(self, data: bytes) -> bool:
        """Queue ``data``; False when there is no peer to send to (nothing written)."""
        raise NotImplementedError

    def wants_write(self) -> bool:
        return False

    def flush(self) -> None:
        return None

    def close(self) -> None:
        raise NotImplementedError

    def local_address(self) -> Address | None:
        return None


class _Socket(Transport):
    """What the socket transports share."""

    _sock: socket.socket

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def local_address(self) -> Address | None:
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

    def _recvfrom(self) -> tuple[bytes, Address | None]:
        try:
            return self._sock.recvfrom(_UDP_MAX)
        except (BlockingIOError, ConnectionRefusedError):
            return b"", None
        except OSError as exc:
            if exc.errno in (errno.EINVAL, errno.ENOTCONN):  # udpout: not bound until the first send
                return b"", None
            raise


class UdpOut(_Socket):
    """Sends to a fixed HOST:PORT; reads whatever reaches its own (ephemeral) port."""

    datagram = True

    def __init__(self, host: str, port: int) -> None:
        self._dest = (socket.gethostbyname(host), port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def read_from(self) -> tuple[bytes, Address | None]:
        return self._recvfrom()

    def write(self, data: bytes) -> bool:
        return self._sendto(data, self._dest)


class UdpIn(_Socket):
    """Listens on HOST:PORT and replies to the peer it was locked onto (:meth:`lock`), never to
    whoever sent last: reading never changes the destination.

    The port is bound exclusively: no SO_REUSEADDR / SO_REUSEPORT, so a second bridge (or a
    passive listener) on the same port cannot share it, and the kernel's split of the datagrams
    between two sockets never happens. A port in use is :class:`PortInUse`."""

    datagram = True

    def __init__(self, host: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUse(exc.errno, f"udpin:{host}:{port}: UDP port {port} is already in use by another "
                                           "process (a second bridge on this link?); one bridge per link") from None
            raise
        self._sock.setblocking(False)
        self._peer: Address | None = None

    def read_from(self) -> tuple[bytes, Address | None]:
        return self._recvfrom()

    def lock(self, peer: Address) -> None:
        self._peer = peer

    def write(self, data: bytes) -> bool:
        return self._peer is not None and self._sendto(data, self._peer)


class _Stream(Transport):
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


class Tcp(_Socket, _Stream):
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


class Serial(_Stream):
    """A raw 8N1 serial port through termios (no pyserial needed)."""

    def __init__(self, device: str, baud: int) -> None:
        import termios

        super().__init__()
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise UserError(f"serial baud {baud} is not supported by this system")
        self._fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            _raw_8n1(self._fd, speed)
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


def _raw_8n1(fd: int, speed: int) -> None:
    """Put a tty in raw 8N1 mode at ``speed`` (a termios ``B...`` constant), no flow control, reads that never wait."""
    import termios

    attrs = termios.tcgetattr(fd)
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
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def open_transport(ep: Endpoint) -> Transport:
    """Open the transport of an endpoint (raises ``OSError`` when it cannot be opened)."""
    if ep.kind == "udpout":
        return UdpOut(ep.host, ep.port)
    if ep.kind == "udpin":
        return UdpIn(ep.host, ep.port)
    if ep.kind == "tcp":
        return Tcp(ep.host, ep.port)
    return Serial(ep.device, ep.baud)
