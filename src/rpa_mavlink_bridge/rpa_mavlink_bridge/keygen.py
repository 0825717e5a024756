"""``mavlink_keygen``: create a MAVLink 2 signing key for the bridge and print the ArduPilot set-up.

It writes a random passphrase (256 bits, URL-safe base64) to the file, mode 600. The
key is the passphrase's SHA-256, the convention of MAVProxy's ``signing setup`` and
Mission Planner, so the same passphrase configures the autopilot, and the bridge's
``signing_key_file`` reads the file as it is.
"""

from __future__ import annotations

import argparse
import hashlib
import secrets
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main, parse_cli_args

from rpa_mavlink_bridge.signing import load_signing_key, write_key_file

STEPS = """\
The key is SHA-256 of that passphrase: 32 bytes, fingerprint sha256:{fingerprint}.
Keep the file secret; anyone who reads it can fly poses into the autopilot.

1. Bridge: start it with the key file (a group- or world-readable file is refused):
     ./rpa run rpa_mavlink_bridge bridge_node --ros-args -p signing_key_file:={path}
   or set signing_key_file: {path} in the bridge's parameter file.
2. Autopilot (ArduPilot 4.x), once, over USB: USB links ignore signing, and the set-up
   message SETUP_SIGNING carries the key in clear, so never send it over a radio or Wi-Fi.
   - MAVProxy (from a shell, so the passphrase is not typed or shown):
       mavproxy.py --master=/dev/ttyACM0 --cmd="module load signing; signing setup $(cat {path})"
     It sends SETUP_SIGNING with the key and the current timestamp, and signs from then on.
   - or Mission Planner: SETUP > Advanced > MAVLink Signing > ADD, paste the passphrase
     (the file's one line), SAVE, then USE while connected.
   The port the bridge uses must speak MAVLink 2 (SERIALn_PROTOCOL = 2); MAVLink 1 is never signed.
3. Ground station: give it the same passphrase (MAVProxy 'signing key', Mission Planner's list),
   or it can no longer command the aircraft over that port.
4. Check: the bridge's diagnostics say signing on, link_rx_bad_signature stays 0, and the
   autopilot is detected. To turn signing off again: Mission Planner 'Disable Signing' or
   MAVProxy 'signing remove', over USB.
"""


def _run(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="mavlink_keygen", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("path", type=Path, help="key file to create, e.g. ~/.config/rpa/mavlink_signing.key")
    p.add_argument("--force", action="store_true", help="replace an existing file (its old key stops working)")
    args = parse_cli_args(p, argv)
    passphrase = secrets.token_urlsafe(32)
    path = write_key_file(args.path, passphrase, force=args.force).resolve()
    key = load_signing_key(path)  # read back as the bridge will: mode and contents checked
    print(f"mavlink_keygen: wrote a MAVLink 2 signing passphrase to {path} (mode 600)")
    print(STEPS.format(path=path, fingerprint=hashlib.sha256(key).hexdigest()[:16]))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="mavlink_keygen")


if __name__ == "__main__":
    raise SystemExit(main())
