"""Resolve and start an executable exactly the way ``ros2 run`` does.

``ros2 run PKG EXE`` finds PKG's install prefix through the ament index
(``share/ament_index/resource_index/packages/PKG`` on ``AMENT_PREFIX_PATH``) and
runs ``<prefix>/lib/PKG/EXE``. ros2cli is not on PyPI, so ``./rpa run`` uses this
module; on a full ROS 2 install ``ros2 run`` does the same thing.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from rpa_common.cli import cli_main
from rpa_common.errors import UserError


def resolve_executable(package: str, executable: str) -> Path:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise UserError(f"package '{package}' not found (is the workspace built and sourced?)") from None
    path = prefix / "lib" / package / executable
    if not path.is_file():
        lib = prefix / "lib" / package
        have = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
        raise UserError(f"no executable '{executable}' in package '{package}'"
                        + (f" (it has: {', '.join(have)})" if have else ""))
    if not os.access(path, os.X_OK):
        raise UserError(f"{path} is not executable")
    return path


def list_executables(package: str) -> list[str]:
    from ament_index_python.packages import get_package_prefix

    lib = Path(get_package_prefix(package)) / "lib" / package
    if not lib.is_dir():
        return []
    return sorted(p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK))


def _main(argv: list[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2 or args[0] in ("-h", "--help"):
        print("usage: ./rpa run PACKAGE EXECUTABLE [args...]", file=sys.stderr)
        return 2 if len(args) < 2 and args[:1] != ["--help"] else 0
    path = resolve_executable(args[0], args[1])
    os.execv(str(path), [str(path), *args[2:]])
    return 0  # not reached


def main(argv: list[str] | None = None) -> int:
    return cli_main(_main, argv, prog="rpa run")


if __name__ == "__main__":
    raise SystemExit(main())
