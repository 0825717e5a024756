"""Which pinned dependencies have a wheel for a 64-bit Raspberry Pi (``./rpa check-aarch64``).

For every package of the non-ROS set pinned in constraints.txt (``requirement_sets.non_ros_pins``:
what ``./rpa`` still pip-installs on top of an apt ROS 2 underlay), plus ``ros-rclpy`` (the compiled
core of the ``ros-jazzy-*`` wheels), this runs

    pip download --no-deps --only-binary=:all: --platform manylinux_2_28_aarch64 --python-version 3.12

with one ``--platform`` per manylinux tag that Ubuntu 24.04 arm64 accepts (glibc 2.39: manylinux_2_17
to manylinux_2_39, and manylinux2014): pip does not widen a PEP 600 tag to older glibc versions itself,
so ``--platform manylinux_2_28_aarch64`` alone misses wheels tagged manylinux_2_17 only. It prints a
table and writes JSON. It needs the package index; no test runs it. A package with no such wheel would
have to be built from source on the Pi (or come from apt).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from requirement_sets import ROOT, non_ros_pins, pins

GLIBC_MAX = 39  # Ubuntu 24.04
PI_PLATFORMS = ["manylinux2014_aarch64", *(f"manylinux_2_{m}_aarch64" for m in range(17, GLIBC_MAX + 1))]
NO_WHEEL_SIGNS = ("No matching distribution found", "Could not find a version that satisfies")


def check(name: str, version: str, dest: Path, platforms: Sequence[str], python: str) -> dict:
    """Download ``name==version``'s wheel for any of ``platforms`` into ``dest/<name>``; report it."""
    where = dest / name
    where.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-deps",
         "--only-binary=:all:", *(a for p in platforms for a in ("--platform", p)), "--python-version", python,
         "-d", str(where), f"{name}=={version}"],
        capture_output=True, text=True)
    wheels = sorted(p.name for p in where.glob("*.whl"))
    row = {"package": name, "version": version, "seconds": round(time.monotonic() - t0, 1)}
    if proc.returncode == 0 and wheels:
        return {**row, "aarch64_wheel": True, "wheel": wheels[0]}
    err = [ln.strip() for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
    if any(sign in ln for ln in err for sign in NO_WHEEL_SIGNS):
        return {**row, "aarch64_wheel": False, "wheel": None, "sdist": sdist(name, version, where),
                "why": err[-1] if err else ""}
    return {**row, "aarch64_wheel": None, "wheel": None, "why": err[-1] if err else f"pip exit {proc.returncode}"}


def sdist(name: str, version: str, where: Path) -> str | None:
    """The source distribution of ``name==version`` (which pip can build on the Pi), or None."""
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--no-deps", "--no-binary=:all:",
         "--no-build-isolation", "-d", str(where / "sdist"), f"{name}=={version}"],
        capture_output=True, text=True)
    found = sorted(p.name for p in (where / "sdist").glob("*.tar.gz")) + sorted(
        p.name for p in (where / "sdist").glob("*.zip"))
    return found[0] if proc.returncode == 0 and found else None


def markdown(rows: list[dict]) -> str:
    lines = ["| package | version | aarch64 wheel | wheel |", "|---|---|---|---|"]
    for r in rows:
        yes = {True: "yes", False: "**no**", None: "error"}[r["aarch64_wheel"]]
        what = r["wheel"] or (f"none; sdist only: {r['sdist']}" if r.get("sdist") else r.get("why", ""))
        lines.append(f"| {r['package']} | {r['version']} | {yes} | {what} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--platform", action="append", default=None,
                    help="a platform tag, repeatable (default: every manylinux aarch64 tag of glibc <= 2.39)")
    ap.add_argument("--python-version", default="3.12")
    ap.add_argument("--dest", type=Path, default=None,
                    help="keep the downloads in this folder (default: a temporary folder, removed at the end)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench_results" / "aarch64_wheels.json")
    ap.add_argument("--also", nargs="*", default=None,
                    help="extra NAME==VERSION to check (default: ros-rclpy at its constraints.txt pin)")
    args = ap.parse_args(argv)
    platforms = args.platform or PI_PLATFORMS
    todo = non_ros_pins()
    also = args.also
    if also is None:
        rclpy = pins(ROOT / "constraints.txt").get("ros-rclpy")
        also = [f"{rclpy[0]}=={rclpy[1]}"] if rclpy else []
    for spec in also:
        if "==" not in spec:
            print(f"check_aarch64_wheels: error: --also wants NAME==VERSION, got {spec!r}", file=sys.stderr)
            return 2
        todo.append(tuple(spec.split("==", 1)))
    dest = args.dest or Path(tempfile.mkdtemp(prefix="rpa-aarch64-wheels-"))
    try:
        rows = _check_all(todo, dest, platforms, args.python_version)
    finally:
        if args.dest is None:
            shutil.rmtree(dest, ignore_errors=True)  # ~580 MB of wheels: nothing of it is needed after
    return _report(rows, platforms, args)


def _check_all(todo: Sequence[tuple[str, str]], dest: Path, platforms: Sequence[str], python: str) -> list[dict]:
    rows = []
    label = platforms[0] if len(platforms) == 1 else f"aarch64 manylinux, glibc <= 2.{GLIBC_MAX}"
    bar = tqdm(todo, desc=f"pip download ({label}, py{python})", unit="pkg")
    for name, version in bar:
        bar.set_postfix_str(name)
        rows.append(check(name, version, dest, platforms, python))
    return rows


def _report(rows: list[dict], platforms: Sequence[str], args: argparse.Namespace) -> int:
    print(markdown(rows))
    missing = [r["package"] for r in rows if r["aarch64_wheel"] is False]
    errors = [r["package"] for r in rows if r["aarch64_wheel"] is None]
    print(f"\n{len(rows)} checked: {len(rows) - len(missing) - len(errors)} with a wheel, "
          f"{len(missing)} without ({', '.join(missing) or '-'}), {len(errors)} errors ({', '.join(errors) or '-'})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "platforms": platforms, "python_version": args.python_version,
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": "pip download --no-deps --only-binary=:all: --platform PLATFORM --python-version PY NAME==VERSION",
        "rows": rows}, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
