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
from typing import Any

from rpa_common.cli import cli_main
from rpa_common.errors import UserError


def ros_value(v: Any, _in_list: bool = False) -> str:
    """A parameter value as ``--ros-args -p name:=value`` expects it (rcl reads it as YAML).

    A string that YAML would read as something else ("0", "true", "1e3", "", "a: b")
    is single-quoted, so a string parameter stays a string; inside a list (YAML's flow
    context, where rcl's libyaml refuses ``[topic:pkg/msg/Type]``) so is any string with
    a ``:`` or ``#``. The one home for it: the bring-up runner and the test helpers both
    build ``-p`` arguments with it.
    """
    import yaml

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x, _in_list=True) for x in v) + "]"
    if isinstance(v, str):
        special = ",[]{}" + (":#" if _in_list else "")
        try:
            plain = yaml.safe_load(v) == v and not any(c in v for c in special)
        except yaml.YAMLError:
            plain = False
        return v if plain else "'" + v.replace("'", "''") + "'"
    return str(v)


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


def run_moved(package: str, executable: str, old: str, argv: list[str] | None = None) -> int:
    """The entry point of an executable that moved to ``package``: ``ros2 run OLD_PACKAGE EXECUTABLE``
    keeps working. Resolves ``package``'s ``executable`` through the ament index, as ``ros2 run`` does,
    and execs it with this process's arguments; where ``package`` is not installed, one line says so
    (exit 2). The old package imports nothing of the new one (it may not depend on it)."""

    def _exec(args: list[str] | None) -> int:
        args = list(sys.argv[1:] if args is None else args)
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        try:
            get_package_prefix(package)
        except PackageNotFoundError:
            raise UserError(f"{executable} now lives in {package}, which is not installed "
                            f"(build and source a workspace with src/{package}; ros2 run {package} {executable})"
                            ) from None
        path = resolve_executable(package, executable)
        os.execv(str(path), [str(path), *args])
        return 0  # not reached

    return cli_main(_exec, argv, prog=f"{old} {executable}")


if __name__ == "__main__":
    raise SystemExit(main())
