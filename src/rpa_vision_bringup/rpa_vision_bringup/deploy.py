"""Deployment on a companion computer (Raspberry Pi): the systemd unit.

``./rpa exec python -m rpa_vision_bringup.deploy install [--user pi] [--config FILE]``
writes ``/etc/systemd/system/rpa-vision.service`` from the template shipped in
``share/rpa_vision_bringup/config/rpa-vision.service``, pointing at this checkout's
``./rpa`` (which builds the venv and workspace on first start), and prints the
``systemctl`` commands to enable it. ``--dest FILE`` writes elsewhere (a dry run).
"""

from __future__ import annotations

import argparse
import os
import pwd
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main
from rpa_common.errors import UserError

DEFAULT_CONFIG = "package://rpa_vision_bringup/config/pi_vps.yaml"


def render_unit(template: str, root: Path, user: str, config: str, domain_id: int = 0,
                discovery: str = "LOCALHOST", dds_allow: str = "") -> str:
    if not (root / "rpa").is_file():
        raise UserError(f"{root} is not an rpa-vision checkout (no ./rpa)")
    if not 0 <= domain_id <= 232:
        raise UserError(f"ROS domain id must be 0..232, got {domain_id}")
    if discovery not in ("LOCALHOST", "SUBNET", "OFF", "SYSTEM_DEFAULT"):
        raise UserError(f"discovery range must be LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT, got {discovery}")
    dds_allow = ",".join(x.strip() for x in dds_allow.split(",") if x.strip())  # systemd splits on spaces
    if dds_allow:  # the ground-station switch (docs/security.md): checked here, applied by ./rpa
        from rpa_vision_bringup.dds_profile import host_ipv4, resolve_allow

        resolve_allow(dds_allow, host_ipv4())
    out = template
    for key, value in {"@ROOT@": str(root), "@USER@": user, "@CONFIG@": config,
                       "@DOMAIN@": str(domain_id), "@DISCOVERY@": discovery, "@DDS_ALLOW@": dds_allow}.items():
        out = out.replace(key, value)
    return out


def _template() -> str:
    from ament_index_python.packages import get_package_share_directory

    return (Path(get_package_share_directory("rpa_vision_bringup")) / "config" / "rpa-vision.service").read_text()


def _run(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="deploy", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    inst = sub.add_parser("install", help="write the systemd unit")
    inst.add_argument("--user", default=os.environ.get("SUDO_USER") or pwd.getpwuid(os.getuid()).pw_name)
    inst.add_argument("--config", default=DEFAULT_CONFIG, help=f"bring-up file (default {DEFAULT_CONFIG})")
    inst.add_argument("--domain-id", type=int, default=0, help="ROS_DOMAIN_ID of the aircraft (default 0)")
    inst.add_argument("--discovery", default=None,
                      help="ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST (default; the nodes are all on board), "
                           "or SUBNET (the default with --ground-station)")
    inst.add_argument("--ground-station", default="", metavar="IFACE|ADDR|CIDR",
                      help="open the ROS graph to a ground station on this interface/subnet (RPA_DDS_ALLOW; "
                           "default: none, UDP on loopback only)")
    inst.add_argument("--dest", type=Path, default=Path("/etc/systemd/system/rpa-vision.service"))
    args = p.parse_args(argv)
    try:
        pwd.getpwnam(args.user)
    except KeyError:
        raise UserError(f"no such user: {args.user}") from None
    root = Path(os.environ.get("RPA_ROOT", Path.cwd())).resolve()
    discovery = args.discovery or ("SUBNET" if args.ground_station else "LOCALHOST")
    unit = render_unit(_template(), root, args.user, args.config, args.domain_id, discovery, args.ground_station)
    args.dest.parent.mkdir(parents=True, exist_ok=True)
    args.dest.write_text(unit)
    print(f"deploy: wrote {args.dest}")
    if args.dest.parent == Path("/etc/systemd/system"):
        print("deploy: now run: sudo systemctl daemon-reload && sudo systemctl enable --now rpa-vision\n"
              "        logs:    journalctl -u rpa-vision -f")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="deploy")


if __name__ == "__main__":
    raise SystemExit(main())
