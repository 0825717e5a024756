"""Repair the ROS 2 Jazzy PyPI wheels' CMake exports inside a virtual environment.

The wheels were built in a manylinux container and their CMake export files name
that container's Python include directory and numpy include directory. A rosidl
build then fails with "Imported target ... includes non-existent path". This
rewrites those two paths, in text files under ``$VIRTUAL_ENV/share`` only, to
this interpreter's real include directories. It never touches system paths, and
it is idempotent: run it after every pip install of a ``ros-jazzy-*`` wheel.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PY = "/opt/python/cp311-cp311"
REPLACEMENTS = {
    f"{BUILD_PY}/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    f"{BUILD_PY}/include/python3.11": sysconfig.get_paths()["include"],
}
SKIP_PARTS = ("parent_prefix_path",)  # ament index markers; the build does not read them


def repair(prefix: Path) -> int:
    changed = 0
    for path in (prefix / "share").rglob("*"):
        if not path.is_file() or path.suffix not in {".cmake", ".txt", ""}:
            continue
        if any(part in path.parts for part in SKIP_PARTS):
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        if BUILD_PY not in text:
            continue
        new = text
        for old, real in REPLACEMENTS.items():
            new = new.replace(old, real)
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed += 1
    return changed


def main() -> int:
    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        print("fix_ros_wheels: refusing to run outside a virtual environment", file=sys.stderr)
        return 2
    n = repair(prefix)
    print(f"fix_ros_wheels: repaired {n} CMake file(s) under {prefix / 'share'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
