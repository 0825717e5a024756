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
"""

from __future__ import annotations

import hashlib
import os
import stat
import string
import time
from enum import StrEnum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink signing timestamps count 10 us from here
NEW_STREAM_WINDOW = 6_000_000  # one minute in signing-timestamp units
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


class SignatureCheck:
    """Judges incoming packets against one key; keeps each stream's newest timestamp for the link's life."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise UserError("the MAVLink 2 signing key must be 32 bytes")
        self._key = key
        self._streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0  # the newest accepted timestamp: our own never falls behind it

    def local_timestamp(self) -> int:
        return max(signing_timestamp(), self.newest)

    def check(self, msg: object) -> Verdict:
        """The verdict on a decoded pymavlink message (its buffer still holds the signature)."""
        buf = bytes(msg.get_msgbuf())  # type: ignore[attr-defined]
        if len(buf) < 13 or buf[0] != mavlink2.PROTOCOL_MARKER_V2 or not buf[2] & _SIGNED_FLAG:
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
        self._streams[stream] = timestamp
        self.newest = max(self.newest, timestamp)
        return Verdict.OK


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
    try:
        check_key_file_mode(p)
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
