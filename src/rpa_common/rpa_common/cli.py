"""CLI entry-point wrapper: a user mistake ends in one readable line and exit code 2."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence

from rpa_common.errors import UserError


def cli_main(fn: Callable[[Sequence[str] | None], int | None], argv: Sequence[str] | None = None,
             prog: str | None = None) -> int:
    """Run ``fn(argv)`` and turn user errors into ``prog: error: message`` and exit code 2.

    ``UserError``, ``FileNotFoundError``, ``PermissionError``, ``IsADirectoryError`` and
    ``ValueError`` raised by our own validation are user mistakes; ``KeyboardInterrupt``
    exits 130 quietly. Anything else is a bug and keeps its traceback.
    """
    name = prog or (sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "rpa")
    try:
        rc = fn(argv)
    except UserError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, FileExistsError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
        what = exc.filename if getattr(exc, "filename", None) else exc
        print(f"{name}: error: {exc.strerror or type(exc).__name__}: {what}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    return int(rc or 0)


def parse_cli_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``argv`` (``sys.argv[1:]`` when None) without its ROS arguments, parsed by ``parser``: the
    first step of every plain CLI a bring-up may start with ``--ros-args``.

    A plain CLI declares no ROS parameter, so a ``-p name:=value`` among them (other than ROS's own
    ``use_sim_time``) is refused in one line rather than ignored: it is meant as an option."""
    args = list(sys.argv[1:] if argv is None else argv)
    for name in ros_parameter_names(args):
        if name != "use_sim_time":
            raise UserError(f"unknown parameter '{name}': {parser.prog} takes no ROS parameters; "
                            "its options are listed by --help")
    return parser.parse_args(strip_ros_args(args))


def ros_parameter_names(argv: Sequence[str]) -> list[str]:
    """The names set with ``-p NAME:=VALUE`` / ``--param NAME:=VALUE`` inside ``--ros-args``."""
    names: list[str] = []
    in_ros = False
    it = iter(argv)
    for a in it:
        if a == "--ros-args":
            in_ros = True
        elif in_ros and a == "--":
            in_ros = False
        elif in_ros and a in ("-p", "--param"):
            value = next(it, "")
            names.append(value.split(":=", 1)[0])
    return names


def strip_ros_args(argv: Sequence[str]) -> list[str]:
    """``argv`` without ROS arguments (``--ros-args ... [--]``), for plain CLIs a bring-up starts.

    The same rule as ``rclpy.utilities.remove_ros_args``, without importing rclpy.
    """
    out: list[str] = []
    in_ros = False
    for a in argv:
        if a == "--ros-args":
            in_ros = True
        elif in_ros and a == "--":
            in_ros = False
        elif not in_ros:
            out.append(a)
    return out


class SignalStop:
    """A stop request that SIGINT and SIGTERM raise instead of ending the process: for a CLI whose
    loop then stops its children and reports (``while not stop.requested: ...``).

    A plain attribute, not a threading.Event: setting an Event takes a lock, which a signal handler
    must not do while the interrupted main thread may hold it. Construct it in the main thread.
    """

    def __init__(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.requested = False
        for s in signals:
            signal.signal(s, self._on_signal)

    def _on_signal(self, *_: object) -> None:
        self.requested = True
