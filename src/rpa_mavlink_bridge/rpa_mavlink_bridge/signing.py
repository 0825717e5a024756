"""MAVLink 2 message signing: the key file, signing outgoing packets, and checking incoming ones.

Incoming signatures are checked here rather than by pymavlink, whose check records a
stream's timestamp before it verifies the signature (a forged packet with a far-future
timestamp would lock the real stream out) and forgets every stream when the decoder is
re-created. The rules are the spec's (mavlink.io, "Message Signing"):

- the signature is the first 6 bytes of SHA-256(key + packet without its signature);
- a stream is (link ID, system ID, component ID); a packet is accepted only if its
  timestamp is newer than the last accepted one of its stream;
- a new stream is accepted only if its timestamp is at most one minute behind ours;
- our own timestamp is the newest of the wall clock (10 us units since 2015-01-01) and
  every accepted incoming timestamp, and grows by one with every packet we sign.

The spec also asks that the timestamps survive a restart; without that, a sequence recorded
off the wire before a restart is a "new stream" within the minute and is accepted packet by
packet. :class:`SignatureCheck` keeps each stream's last accepted timestamp, and the newest
one we sent, in a state file (:func:`state_file_for`: the key file's name plus
``.timestamps``, next to it, mode 600 like the key). It is written atomically (a temporary
file, fsync, rename), at most every ``save_period_s`` while packets are accepted (never per
packet), at start-up (so a file that cannot be written is reported at once) and on a clean
close. A crash (kill -9, power loss) can lose what was accepted since the last write, at most
``save_period_s`` of it: a recording of that window is accepted once more after the restart.
It cannot hold the lock: the live autopilot's next heartbeat is newer than anything recorded
and takes the lock back (:meth:`SignatureCheck.check` with ``takeover``). No margin is added
for it: ArduPilot without GPS or RTC, like pymavlink, advances its timestamp by one per packet
and otherwise follows ours, so on udpin (where the bridge is silent until it locks) a margin
in seconds would lock it out for hours.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import string
import time
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError, read_user_bytes

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink signing timestamps count 10 us from here
NEW_STREAM_WINDOW = 6_000_000  # one minute in signing-timestamp units
TICKS_PER_S = 100_000  # signing-timestamp units per second
STATE_SUFFIX = ".timestamps"
STATE_SAVE_PERIOD_S = 2.0
_STATE_FORMAT = 1
_STATE_MAX_BYTES = 1 << 20  # 256 link IDs x 255 x 255 streams would not fit; a real link has a handful
_UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})  # telemetry radios inject it unsigned
_SIGNED_FLAG = 0x01


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp of a wall-clock time (default now): 10 us units since 2015-01-01."""
    t = time.time() if now_s is None else now_s
    return int((max(t, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


class Verdict(StrEnum):
    OK = "ok"
    UNSIGNED = "unsigned"            # no signature where one is required
    BAD_SIGNATURE = "bad_signature"  # signed with another key, or altered
    REPLAYED = "replayed"            # a valid signature, but not newer than its stream's last packet


Stream = tuple[int, int, int]  # (link ID, system ID, component ID)


def state_file_for(key_file: str | Path) -> Path:
    """Where the signing timestamps of a key are kept: next to the key file, its name plus ``.timestamps``."""
    p = Path(key_file).expanduser()
    return p.with_name(p.name + STATE_SUFFIX)


class SignatureCheck:
    """Judges incoming packets against one key; keeps each stream's newest timestamp, across restarts when
    given a ``state_file``.

    ``check(msg, takeover=True)`` is the stricter test for a packet that would move the link's lock to
    another address: it must also be newer than every timestamp seen so far, on any stream.
    """

    def __init__(self, key: bytes, state_file: str | Path | None = None, save_period_s: float = STATE_SAVE_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if len(key) != 32:
            raise UserError("the MAVLink 2 signing key must be 32 bytes")
        self._key = key
        self._streams: dict[Stream, int] = {}
        self.newest = 0  # the newest accepted timestamp: our own never falls behind it
        self.sent = 0    # the newest timestamp we signed (set by the link), kept across restarts too
        self._sent_floor = 0
        self.state_file = Path(state_file).expanduser() if state_file else None
        self.save_period_s = save_period_s
        self.saves = 0
        self.save_errors = 0
        self.last_save_error = ""
        self._clock = clock
        self._dirty = False
        self._saved_sent = 0
        self._next_save = -float("inf")
        self.restored = 0  # streams read back from the state file
        self.restored_clean = True  # the file read back was written by a clean close
        if self.state_file is not None:
            self._load()
            self.save()  # marks the file as in use (not closed cleanly), and says at once if it cannot be written

    def local_timestamp(self) -> int:
        return max(signing_timestamp(), self.newest, self._sent_floor, self.sent)

    def last(self, stream: Stream) -> int | None:
        return self._streams.get(stream)

    def check(self, msg: object, takeover: bool = False) -> Verdict:
        """The verdict on a decoded pymavlink message (its buffer still holds the signature)."""
        buf = bytes(msg.get_msgbuf())  # type: ignore[attr-defined]
        if len(buf) < 13 or buf[0] != mavlink2.PROTOCOL_MARKER_V2 or not buf[2] & _SIGNED_FLAG:
            if takeover:
                return Verdict.UNSIGNED
            return Verdict.OK if msg.get_msgId() in _UNSIGNED_ALLOWED else Verdict.UNSIGNED  # type: ignore[attr-defined]
        if hashlib.sha256(self._key + buf[:-6]).digest()[:6] != buf[-6:]:
            return Verdict.BAD_SIGNATURE
        stream = (buf[-13], msg.get_srcSystem(), msg.get_srcComponent())  # type: ignore[attr-defined]
        timestamp = int.from_bytes(buf[-12:-6], "little")
        last = self._streams.get(stream)
        if last is None and timestamp + NEW_STREAM_WINDOW < self.local_timestamp():
            return Verdict.REPLAYED
        if last is not None and timestamp <= last:
            return Verdict.REPLAYED
        if takeover and timestamp <= self.newest:
            return Verdict.REPLAYED
        self._streams[stream] = timestamp
        self.newest = max(self.newest, timestamp)
        self._dirty = True
        self.save_if_due()
        return Verdict.OK

    # ---- the state file ---------------------------------------------------------------------
    def save_if_due(self) -> None:
        """Write the state file if something changed and the last write is ``save_period_s`` old."""
        if self.state_file is not None and (self._dirty or self.sent > self._saved_sent) \
                and self._clock() >= self._next_save:
            self.save()

    def save(self, clean: bool = False) -> bool:
        """Write the state file now (atomically); ``clean``: the link is closing. False (counted, with the
        reason in ``last_save_error``) when it cannot be written; the link goes on."""
        if self.state_file is None:
            return True
        self._next_save = self._clock() + self.save_period_s
        streams = dict(self._streams)
        with contextlib.suppress(UserError, FileNotFoundError):  # another bridge with the same key keeps its streams
            for k, v in _parse_state(self.state_file)[0].items():
                streams[k] = max(v, streams.get(k, 0))
        sent = max(self.sent, self._sent_floor)
        doc = {"format": _STATE_FORMAT, "clean": clean, "save_period_s": self.save_period_s, "sent": sent,
               "streams": [[*k, v] for k, v in sorted(streams.items())]}
        try:
            _write_atomically(self.state_file, (json.dumps(doc) + "\n").encode("ascii"))
        except OSError as exc:
            self.save_errors += 1
            self.last_save_error = f"cannot write the signing state file {self.state_file}: {exc.strerror or exc}"
            return False
        self._dirty = False
        self._saved_sent = sent
        self.saves += 1
        return True

    def _load(self) -> None:
        assert self.state_file is not None
        try:
            streams, sent, clean, period = _parse_state(self.state_file)
        except FileNotFoundError:
            return  # the first run with this key
        self._streams = dict(streams)
        self.newest = max(self._streams.values(), default=0)
        # Ours follow the wall clock; after a crash, what we sent since the last write is covered too.
        self._sent_floor = sent + (0 if clean else int(2 * period * TICKS_PER_S)) if sent else 0
        self.restored = len(self._streams)
        self.restored_clean = clean


def _parse_state(path: Path) -> tuple[dict[Stream, int], int, bool, float]:
    """(streams, newest sent, closed cleanly, save period) of a state file; FileNotFoundError when there is
    none; a UserError line when it is not one (refused: trusting it blindly would reopen the replay)."""
    if not path.exists():
        raise FileNotFoundError(path)
    data = read_user_bytes(path, "signing state file", max_bytes=_STATE_MAX_BYTES)
    try:
        doc = json.loads(data)
        if doc.get("format") != _STATE_FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, expected {_STATE_FORMAT}")
        streams = {}
        for link_id, sysid, compid, ts in doc["streams"]:
            if not (0 <= link_id <= 255 and 0 <= sysid <= 255 and 0 <= compid <= 255 and 0 <= ts < 1 << 48):
                raise ValueError(f"stream {[link_id, sysid, compid, ts]} out of range")
            streams[(int(link_id), int(sysid), int(compid))] = int(ts)
        sent = int(doc.get("sent", 0))
        period = float(doc.get("save_period_s", STATE_SAVE_PERIOD_S))
        if not (0 <= sent < 1 << 48 and 0 <= period <= 3600):
            raise ValueError("sent or save_period_s out of range")
        return streams, sent, bool(doc.get("clean", False)), period
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise UserError(f"signing state file {path} is not valid ({exc}); delete it to start afresh "
                        "(a sequence recorded before then is then accepted again for one minute)") from None


def _write_atomically(path: Path, data: bytes) -> None:
    """``data`` into ``path`` whole or not at all: a mode-600 temporary file beside it, fsync, rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
    try:
        os.fchmod(fd, 0o600)  # the key's permissions, whatever the umask
        os.write(fd, data)
        os.fsync(fd)
    except OSError:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    os.close(fd)
    os.replace(tmp, path)


def sign_outgoing(mav: mavlink2.MAVLink, key: bytes, link_id: int) -> None:
    """Sign every packet an encoder packs (pymavlink adds one to the timestamp per packet)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp()
    mav.signing.sign_outgoing = True


def check_key_file_mode(p: Path) -> None:
    """Refuse a key file that its group or others may read or write, as ssh does with private keys."""
    mode = stat.S_IMODE(p.stat().st_mode)
    if mode & 0o077:
        raise UserError(f"signing key file '{p}' is accessible by group or others (mode {mode:04o}); "
                        f"the key must stay secret: run 'chmod 600 {p}'")


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key stored in ``path``.

    Accepted contents: exactly 32 raw bytes; 64 hexadecimal digits; or any other text,
    taken as a passphrase whose SHA-256 is the key (the MAVProxy / Mission Planner
    convention, so the same passphrase configures the autopilot). A file that group or
    others may access is refused (:func:`check_key_file_mode`).
    """
    p = Path(path).expanduser()
    data = read_user_bytes(p, "signing key file", max_bytes=4096)  # a key or a passphrase: a few bytes
    try:
        check_key_file_mode(p)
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


def write_key_file(path: str | Path, passphrase: str, force: bool = False) -> Path:
    """Write ``passphrase`` to ``path`` with mode 600 from the first byte (never over an existing file
    unless ``force``; then it is replaced whole, atomically)."""
    p = Path(path).expanduser()
    if p.exists() and not force:
        raise UserError(f"'{p}' exists; pass --force to replace it (whatever it signs stops working)")
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, (passphrase + "\n").encode("ascii"))
    finally:
        os.close(fd)
    os.replace(tmp, p)
    return p
