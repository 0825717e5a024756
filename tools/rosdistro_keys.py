"""Refresh test/data/rosdistro_keys.yaml from a ros/rosdistro checkout (no network).

    python tools/rosdistro_keys.py ROSDISTRO [--out test/data/rosdistro_keys.yaml] [--check]

ROSDISTRO is a clone of https://github.com/ros/rosdistro: a work tree, or a bare git directory (the
files are then read at HEAD with ``git show``). For every dependency named in this workspace's
``package.xml`` files that is not one of its own packages, and for every name in
:data:`CANDIDATES` (the keys one might guess for the pip-only modules), it records:

- a key of ``rosdep/python.yaml`` or ``rosdep/base.yaml``: what it installs on Ubuntu noble
  (``apt X`` or ``pip X``), under ``rosdep_keys``;
- a package released in ``jazzy/distribution.yaml``: its repository, under ``ros_packages``;
- anything else: under ``absent_keys`` (``rosdep install`` would fail on it).

The header says which commit of which file the names come from, with the commit dates, so the
test (test/test_package_xml_rosdep.py) reads names that are as true as the checkout. ``--check``
writes nothing and exits 1 when the file would change.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "test" / "data" / "rosdistro_keys.yaml"
UBUNTU = "noble"  # the Ubuntu release of ROS 2 Jazzy (REP 2000)
DISTRO = "jazzy"
DEP_TAGS = ("depend", "build_depend", "buildtool_depend", "build_export_depend", "exec_depend", "test_depend")
ROSDEP_FILES = ("rosdep/python.yaml", "rosdep/base.yaml")
DISTRIBUTION = f"{DISTRO}/distribution.yaml"
VENDORED = "vendor_interfaces"

CANDIDATES = (
    # pymavlink: python-pymavlink was removed with rosdistro's legacy Python 2 keys (#51719, 2026-07-17)
    # and python3-pymavlink-pip added (#52833, 2026-07-22)
    "python-pymavlink", "python3-pymavlink", "python3-pymavlink-pip",
    # torch: python-pytorch-pip is the legacy name (anchor migrate_eol_2025_04_30_python3_pytorch_pip)
    "python-pytorch-pip", "python3-pytorch-pip", "python3-torch",
    "python3-rosbags-pip", "python-rosbags-pip",
    "python3-mcap-pip", "python-mcap-pip", "python3-mcap",
    "python3-lz4", "python-lz4", "python3-zstandard", "python3-zstd",
    "python3-efficientnet-lite-pytorch-pip",
)


class RosdistroError(Exception):
    pass


class Checkout:
    """Files and commit facts of a rosdistro clone (work tree or bare git directory)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.bare = not (path / "rosdep").is_dir()
        try:
            self.head = self._git("rev-parse", "HEAD")
        except RosdistroError:
            raise RosdistroError(f"{path}: not a git clone of ros/rosdistro") from None

    def _git(self, *args: str) -> str:
        proc = subprocess.run(["git", "-C", str(self.path), *args], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RosdistroError(f"git {' '.join(args)}: {proc.stderr.strip()}")
        return proc.stdout.strip()

    def read(self, rel: str) -> str:
        if self.bare:
            return self._git("show", f"HEAD:{rel}")
        try:
            return (self.path / rel).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise RosdistroError(f"{self.path}: no {rel}") from None

    def last_change(self, rel: str = "") -> tuple[str, str]:
        """(commit, ISO date in UTC) of the last commit that changed ``rel`` (the HEAD commit for "")."""
        out = self._git("log", "-1", "--format=%H %ct", "HEAD", *(["--", rel] if rel else []))
        if not out:
            raise RosdistroError(f"{self.path}: no commit touches {rel}")
        commit, ts = out.split()
        return commit, datetime.fromtimestamp(int(ts), UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def workspace_deps(root: Path = ROOT) -> set[str]:
    """Every dependency named in the workspace's package.xml files, less the workspace's own packages
    (the vendored interfaces count as the ROS packages they stand in for)."""
    xmls = sorted(root.glob("src/**/package.xml"))
    # the vendored interfaces (src/vendor_interfaces/) stand in for the ROS packages of the same name
    own = {ET.parse(p).getroot().findtext("name") for p in xmls if VENDORED not in p.parts}
    deps = {(e.text or "").strip() for p in xmls for t in DEP_TAGS for e in ET.parse(p).getroot().iter(t)}
    return deps - own - {""}


def ubuntu_rule(rule: object) -> str | None:
    """What a rosdep rule installs on Ubuntu noble: ``apt a b``, ``pip a b``, or None (not there)."""
    if not isinstance(rule, dict) or "ubuntu" not in rule:
        return None
    r = rule["ubuntu"]
    if isinstance(r, dict) and not ({"pip", "apt", "source"} & set(r)):  # per-release entries
        r = r.get(UBUNTU, r.get("*"))
    if r is None:
        return None
    if isinstance(r, list):
        return "apt " + " ".join(r)
    if isinstance(r, dict):
        for installer in ("apt", "pip"):
            if installer in r:
                pk = r[installer]
                pk = pk.get("packages", []) if isinstance(pk, dict) else pk
                return f"{installer} " + " ".join(pk)
    return None


def collect(co: Checkout, wanted: set[str]) -> dict:
    rosdep: dict[str, dict] = {}
    for rel in ROSDEP_FILES:
        rules = yaml.safe_load(co.read(rel)) or {}
        for key in sorted(wanted & set(rules)):
            installs = ubuntu_rule(rules[key])
            if installs is not None:
                rosdep[key] = {"file": rel, "ubuntu": installs}
    dist = yaml.safe_load(co.read(DISTRIBUTION)) or {}
    released: dict[str, str] = {}
    for repo, entry in (dist.get("repositories") or {}).items():
        rel_ = (entry or {}).get("release") or {}
        for pkg in rel_.get("packages") or ([repo] if rel_ else []):
            released[pkg] = repo
    ros: dict[str, list[str]] = {}
    for pkg in sorted(wanted - set(rosdep)):
        if pkg in released:
            ros.setdefault(released[pkg], []).append(pkg)
    absent = sorted(wanted - set(rosdep) - {p for v in ros.values() for p in v})
    head, head_date = co.last_change()
    files = {}
    for rel in (*ROSDEP_FILES, DISTRIBUTION):
        c, d = co.last_change(rel)
        files[rel] = {"commit": c, "date_utc": d}
    return {
        "provenance": {"repo": "ros/rosdistro", "head_commit": head, "head_date_utc": head_date,
                       "files": files},
        "rosdep_keys": rosdep,
        "ros_packages": {k: sorted(v) for k, v in sorted(ros.items())},
        "absent_keys": absent,
    }


HEADER = """\
# rosdep keys and ROS 2 Jazzy packages this workspace's package.xml files name (and the keys one
# might guess for its pip-only modules), as a ros/rosdistro checkout defines them. Written by
#   python tools/rosdistro_keys.py <rosdistro clone>
# (do not edit by hand); read by test/test_package_xml_rosdep.py. Each file's commit is the last
# one that changed it before the checkout's HEAD.
"""


def render(data: dict) -> str:
    return HEADER + yaml.safe_dump(data, sort_keys=False, width=110)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="rosdistro_keys", description=__doc__.split("\n\n")[0])
    p.add_argument("rosdistro", type=Path, help="a clone of ros/rosdistro (work tree or bare git directory)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--check", action="store_true", help="exit 1 if --out would change; write nothing")
    args = p.parse_args(argv)
    try:
        text = render(collect(Checkout(args.rosdistro), workspace_deps() | set(CANDIDATES)))
    except (RosdistroError, yaml.YAMLError) as exc:
        print(f"rosdistro_keys: {exc}", file=sys.stderr)
        return 2
    if args.check:
        old = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if old != text:
            print(f"rosdistro_keys: {args.out} is not current for {args.rosdistro}", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    print(f"rosdistro_keys: wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
