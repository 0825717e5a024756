"""The MAVLink 2 session with the autopilot (pymavlink for the protocol, no ROS).

One background thread looks after the transport (:mod:`rpa_mavlink_bridge.transports`):
it opens it (and re-opens it after a failure or a link loss), sends HEARTBEAT at a
fixed rate, reads and decodes what comes back, detects the autopilot by its heartbeat,
and flushes what a stream could not take at once. :meth:`MavlinkLink.send` packs and
writes from the caller's thread on the non-blocking transport, so a pose costs no
thread hand-off and a caller never waits on the link (the lock it shares with the
thread is only ever held for such non-blocking writes).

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
process-global ``MAVLINK20`` switch. URLs: :mod:`rpa_mavlink_bridge.endpoint`;
signing: :mod:`rpa_mavlink_bridge.signing`.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError
from rpa_common.workers import Worker

from rpa_mavlink_bridge.endpoint import parse_url
from rpa_mavlink_bridge.signing import SignatureCheck, Verdict, sign_outgoing
from rpa_mavlink_bridge.transports import Address, PortInUse, Transport, open_transport

MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197

_NOT_A_VEHICLE = frozenset({
    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_ADSB, mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ANTENNA_TRACKER,
    mavlink2.MAV_TYPE_FLARM, mavlink2.MAV_TYPE_SERVO, mavlink2.MAV_TYPE_ODID,
    mavlink2.MAV_TYPE_BATTERY, mavlink2.MAV_TYPE_CHARGING_STATION, mavlink2.MAV_TYPE_LOG,
    mavlink2.MAV_TYPE_OSD, mavlink2.MAV_TYPE_IMU, mavlink2.MAV_TYPE_GPS, mavlink2.MAV_TYPE_WINCH,
})


class _AutopilotTimeout(OSError):
    """The autopilot stopped sending heartbeats."""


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
    signing_state_file: str = ""  # where the signing timestamps survive a restart ("": kept in memory only)
    autopilot_system_id: int = 0  # 0: lock onto the first autopilot heard
    autopilot_component_id: int = 0  # 0: whichever component of that system sends the autopilot's heartbeat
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
    rx_bad_signature: int = 0  # rejected by signature checks (wrong key, unsigned, replay): all of them
    rx_unsigned: int = 0       # of which unsigned while signing is on
    rx_replayed: int = 0       # of which validly signed but not newer than their stream (a replay)
    rx_foreign: int = 0        # datagrams from an address other than the autopilot's, dropped
    peer_locks: int = 0        # times the link locked onto the autopilot's address (once per open, or a takeover)
    peer_takeovers: int = 0    # of which a signed autopilot heartbeat newer than anything seen, from a new address
    signing_state_saves: int = 0   # writes of the signing state file
    signing_state_errors: int = 0  # writes that failed (the reason: error_messages["signing_state"])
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
    own = t.__module__ == "builtins" or t.__module__.startswith("rpa_mavlink_bridge.")
    return t.__name__ if own else f"{t.__module__}.{t.__name__}"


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
    peer: Address | None = None  # UDP: the autopilot's address, the only one read from and replied to
    stats: LinkStats = field(default_factory=LinkStats)


class MavlinkLink:
    """A MAVLink 2 endpoint with identity, heartbeat, autopilot detection and reconnect."""

    def __init__(self, config: LinkConfig, clock: Callable[[], float] = time.monotonic,
                 on_receive: Callable[[], None] | None = None) -> None:
        """``on_receive()`` is called (on the link thread; it must not block) each time a message joins
        :meth:`drain_received`'s queue, e.g. an rclpy guard condition's ``trigger``."""
        if not 1 <= config.system_id <= 255:
            raise UserError(f"system_id {config.system_id} must be 1..255")
        if not 1 <= config.component_id <= 255:
            raise UserError(f"component_id {config.component_id} must be 1..255")
        if config.signing_key is not None and len(config.signing_key) != 32:
            raise UserError("the MAVLink 2 signing key must be 32 bytes")
        self.config = config
        self._on_receive = on_receive
        self.endpoint = parse_url(config.url, config.baud)
        self._clock = clock
        self._lock = threading.Lock()     # guards _shared (state, counters)
        self._io_lock = threading.Lock()  # guards _transport and the encoder; held only for non-blocking writes
        self._shared = _Shared()
        self._transport: Transport | None = None
        self._rx: collections.deque = collections.deque(maxlen=config.rx_queue_size)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._worker: Worker | None = None
        self._failures = 0  # consecutive open/transport failures, for the back-off
        self._next_open = 0.0  # when the link thread may open the transport again
        self._enc = self._new_mav(for_decoding=False)
        self._first: Transport | None = None  # udpin: bound by start(), so a port in use fails the start
        # One for the link's life, and across restarts with a state file: a replay stays a replay.
        self._sig = SignatureCheck(config.signing_key, config.signing_state_file or None) \
            if config.signing_key is not None else None
        self._sig_errors_seen = 0

    # ------------------------------------------------------------ public API
    def start(self) -> MavlinkLink:
        """Start the link thread. udpin binds its port here first: a port another process holds is a
        :class:`UserError` naming it (one bridge per link), not an error retried for ever."""
        if self._worker is None:
            if self.endpoint.kind == "udpin":
                try:
                    self._first = open_transport(self.endpoint)
                except PortInUse as exc:
                    raise UserError(exc.strerror) from None
                except OSError:
                    pass  # e.g. an address not up yet: the link thread retries it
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
        if self._first is not None:  # started, never run
            with contextlib.suppress(OSError):
                self._first.close()
            self._first = None
        if self._sig is not None:
            with self._io_lock:  # no packet is being signed while the newest timestamp is written
                self._sig.save(clean=True)
            self._note_state_errors()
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

    @property
    def peer(self) -> Address | None:
        """UDP: the address locked onto (the autopilot's first valid heartbeat since the transport opened)."""
        return self._shared.peer

    def stats(self) -> LinkStats:
        with self._lock:
            st = self._shared.stats
            if self._sig is not None:
                st.signing_state_saves, st.signing_state_errors = self._sig.saves, self._sig.save_errors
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
        sh.peer = None  # the socket is gone, and its lock with it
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
        if self.config.signing_key is not None and not for_decoding:  # the decoder's checks are self._sig's
            sign_outgoing(mav, self.config.signing_key, self.config.signing_link_id)
        return mav

    def _pack(self, msg: object) -> bytes:
        enc = self._enc
        if self.config.signing_key is not None:
            # Follow the wall clock, so a restarted peer never sees timestamps from the past.
            # and never fall behind a timestamp the autopilot sent (the spec's rule).
            # A restored state file also keeps them ahead of what we sent before a restart.
            enc.signing.timestamp = max(enc.signing.timestamp, self._sig.local_timestamp())
        buf = msg.pack(enc)  # type: ignore[attr-defined]
        enc.seq = (enc.seq + 1) % 256
        if self._sig is not None:
            self._sig.sent = enc.signing.timestamp
        return buf

    def _write(self, transport: Transport, msg: object) -> bool:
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

    def _open(self) -> Transport | None:
        try:
            t, self._first = self._first, None
            if t is None:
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
            sh.peer = None  # a new transport locks afresh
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
        self._next_open = self._clock()
        while not self._stop.is_set():
            transport = self._open_when_due()
            if transport is not None:
                self._session(transport)
        self._close_transport()
        self._set(autopilot=None)

    def _open_when_due(self) -> Transport | None:
        """Open the transport once the back-off is over; None while waiting, or when opening failed."""
        now = self._clock()
        if now < self._next_open:
            self._wait([self._wake_r], self._next_open - now)
            self._drain_wake()
            return None
        transport = self._open()
        if transport is None:
            self._next_open = self._clock() + self._backoff_s()
        return transport

    def _session(self, transport: Transport) -> None:
        """Serve an open transport until close(), a transport error or a silent autopilot."""
        dec = self._new_mav(for_decoding=True)
        next_hb = self._clock()
        try:
            while not self._stop.is_set():
                next_hb = self._heartbeat_if_due(transport, next_hb)
                self._serve(transport, dec, next_hb)
                if self._autopilot_timed_out():
                    raise _AutopilotTimeout(f"no autopilot heartbeat for {self.config.autopilot_timeout_s:g} s")
        except Exception as exc:  # TransportClosed, any OSError, termios.error, anything else: retried
            self._session_failed(exc)

    def _heartbeat_if_due(self, transport: Transport, next_hb: float) -> float:
        """Send our HEARTBEAT when it is due; the time of the next one."""
        now = self._clock()
        if now < next_hb:
            return next_hb
        with self._io_lock:
            self._write(transport, self._heartbeat())
        self._count("heartbeats_sent")
        period = 1.0 / self.config.heartbeat_rate_hz
        next_hb += period
        return now + period if next_hb < now else next_hb  # fell behind (suspended process): do not burst

    def _serve(self, transport: Transport, dec: mavlink2.MAVLink, next_hb: float) -> None:
        """Wait (at most until the next heartbeat or autopilot deadline) and read, write, wake."""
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
        if self._sig is not None:
            self._sig.save_if_due()
            self._note_state_errors()

    def _note_state_errors(self) -> None:
        """A failed write of the signing state file: counted by the check, its message kept here."""
        sig = self._sig
        if sig is not None and sig.save_errors != self._sig_errors_seen:
            self._sig_errors_seen = sig.save_errors
            with self._lock:
                self._shared.stats.error_messages["signing_state"] = sig.last_save_error
                self._shared.stats.errors["signing_state"] = sig.save_errors

    def _session_failed(self, exc: BaseException) -> None:
        """Close the transport and count the loss; re-open at once after a silent autopilot, else back off."""
        timed_out = isinstance(exc, _AutopilotTimeout)
        if not timed_out:
            self._record_error(exc, "link")
            self._failures += 1
        self._close_transport()
        with self._lock:
            self._link_down_locked(exc)
        self._next_open = self._clock() + (0.0 if timed_out else self._backoff_s())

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

    def _read(self, transport: Transport, dec: mavlink2.MAVLink) -> None:
        for _ in range(64):  # bounded, so a flood cannot starve the writer
            data, source = transport.read_from()
            if not data:
                return
            peer = self._shared.peer
            if transport.datagram:
                _reset_parser(dec)  # a datagram holds whole packets: nothing carries over from another sender
            if peer is not None and source != peer:
                if self._sig is None or not self._takeover(dec, data, transport, source):
                    self._count("rx_foreign")  # it can neither move the lock nor feed the node
                continue
            for m in dec.parse_buffer(data) or []:
                self._handle(m, transport, source)

    def _takeover(self, dec: mavlink2.MAVLink, data: bytes, transport: Transport, source: Address | None) -> bool:
        """Signing on, a datagram from another address than the locked one: it takes the lock only with a
        signed autopilot heartbeat newer than any timestamp seen (a rebooted autopilot on a new port does;
        a recorded sequence cannot). Nothing else in it is parsed into state."""
        msgs = dec.parse_buffer(data) or []
        for i, m in enumerate(msgs):
            if m.get_type() != "HEARTBEAT" or not self._is_autopilot(
                    m, m.get_srcSystem(), m.get_srcComponent(), self._shared.autopilot):  # type: ignore[attr-defined]
                continue
            if self._sig.check(m, takeover=True) != Verdict.OK:  # type: ignore[union-attr]
                continue
            with self._lock:
                sh = self._shared
                transport.lock(source)  # type: ignore[arg-type]
                sh.peer = source
                sh.stats.peer_locks += 1
                sh.stats.peer_takeovers += 1
            self._handle(m, transport, source, checked=True)
            for later in msgs[i + 1:]:
                self._handle(later, transport, source)
            return True
        return False

    def _handle(self, m: object, transport: Transport, source: Address | None, checked: bool = False) -> None:
        mtype = m.get_type()  # type: ignore[attr-defined]
        if mtype == "BAD_DATA":
            self._count("rx_bad")
            return
        if not checked and not self._signature_ok(m):
            return
        self._count("rx_messages")
        src_sys, src_comp = m.get_srcSystem(), m.get_srcComponent()  # type: ignore[attr-defined]
        now = self._clock()
        with self._lock:
            sh = self._shared
            ap = sh.autopilot
            if mtype == "HEARTBEAT" and self._is_autopilot(m, src_sys, src_comp, ap):
                if source is not None and sh.peer is None:  # UDP: the autopilot's address, from now on
                    transport.lock(source)
                    sh.peer = source
                    sh.stats.peer_locks += 1
                sh.autopilot = Autopilot(src_sys, src_comp, m, now)
                if ap is None:  # the heartbeat's content is in place before the state says connected
                    sh.generation += 1
                    sh.state = LinkState.CONNECTED
                    self._failures = 0
                sh.stats.autopilot_heartbeats += 1
                ap = sh.autopilot
        if ap is not None and src_sys == ap.system_id:
            self._rx.append((now, m))
            if self._on_receive is not None:
                try:
                    self._on_receive()
                except Exception as exc:  # the node's hook must never take the link down
                    self._record_error(exc, "on_receive")

    def _signature_ok(self, m: object) -> bool:
        """With signing on: count and refuse what is unsigned, wrongly signed or replayed."""
        if self._sig is None:
            return True
        verdict = self._sig.check(m)
        if verdict == Verdict.OK:
            return True
        with self._lock:
            st = self._shared.stats
            st.rx_bad_signature += 1
            if verdict == Verdict.UNSIGNED:
                st.rx_unsigned += 1
            elif verdict == Verdict.REPLAYED:
                st.rx_replayed += 1
        return False

    def _is_autopilot(self, m: object, src_sys: int, src_comp: int, ap: Autopilot | None) -> bool:
        """A vehicle's autopilot heartbeat, from the configured (or the already followed) system and component."""
        if getattr(m, "autopilot", mavlink2.MAV_AUTOPILOT_INVALID) == mavlink2.MAV_AUTOPILOT_INVALID:
            return False
        if getattr(m, "type", None) in _NOT_A_VEHICLE:
            return False
        want_sys = self.config.autopilot_system_id or (ap.system_id if ap is not None else 0)
        want_comp = self.config.autopilot_component_id or (ap.component_id if ap is not None else 0)
        return want_sys in (0, src_sys) and want_comp in (0, src_comp)


def _reset_parser(dec: mavlink2.MAVLink) -> None:
    """Forget a partial packet (pymavlink keeps it for the next bytes, right on a stream, wrong across datagrams)."""
    dec.buf = bytearray()
    dec.buf_index = 0
    dec.expected_length = mavlink2.HEADER_LEN_V1 + 2
