"""MAVLink 2 message signing: the key file, and the signing set-up of pymavlink's ``MAVLink`` objects."""

from __future__ import annotations

import hashlib
import string
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rpa_common.errors import UserError

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink signing timestamps count 10 us from here


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp of a wall-clock time (default now): 10 us units since 2015-01-01."""
    t = time.time() if now_s is None else now_s
    return int((max(t, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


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


def setup_signing(mav: mavlink2.MAVLink, key: bytes, link_id: int, for_decoding: bool) -> None:
    """Sign every outgoing packet of an encoder, or accept only signed packets on a decoder
    (RADIO_STATUS excepted: telemetry radios inject it unsigned)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp()
    if for_decoding:
        mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id == mavlink2.MAVLINK_MSG_ID_RADIO_STATUS
    else:
        mav.signing.sign_outgoing = True
