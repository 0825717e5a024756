"""The entry point every node of the suite shares.

``run_node(MyNode, description=...)`` gives a node:
- ``--help`` (and ``-h``) that prints the description and the node's parameters
  without starting ROS, so ``ros2 run pkg exe --help`` is instant;
- ROS arguments (``--ros-args -p name:=value ...``) passed through to rclpy; each ``--params-file``
  checked first (a regular file of at most 1 MiB: rcl would read a device or a FIFO without end);
- a :class:`~rpa_common.errors.UserError` at start-up (a bad parameter, a missing
  file) reported as one line with exit code 2;
- clean shutdown on SIGINT / SIGTERM, or when a callback raises :class:`NodeFinished`:
  the node's ``close()`` (if any) runs, the node is destroyed, rclpy shut down, exit 0;
- :class:`NodeFailed` raised from a callback (e.g. a worker thread that gave up, see
  :mod:`rpa_common.workers`): one line on stderr, the same clean shutdown, exit 1, so a
  supervisor (systemd, the bring-up runner) respawns the node;
- glibc malloc keeping large freed buffers (:mod:`rpa_common.memory`): receiving images costs no
  page faults per frame;
- an exception out of ``spin()`` once shutdown has begun (rclpy's context no longer ok, or
  SIGTERM received) is rclpy's own shutdown race, seen under load: a callback scheduled just
  before the context went away meets an rcl handle that is gone ("Unable to convert call
  argument '0' to Python object", ros/joint_state_publisher#117). It is one warning line and the
  same clean exit 0, not a traceback and exit 1. Before shutdown such an exception is a bug and
  still propagates.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from collections.abc import Callable, Sequence

from rpa_common.errors import UserError, read_user_bytes
from rpa_common.memory import keep_large_buffers_unless_disabled


class NodeFinished(Exception):
    """Raise from a callback when the node's job is done: spinning stops and the exit code is 0."""


class NodeFailed(Exception):
    """Raise from a callback when the node cannot go on: spinning stops and the exit code is 1."""


def run_node(factory: Callable[[], object], description: str, argv: Sequence[str] | None = None,
             parameters_help: str = "", multithreaded: bool = False) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    prog = args[0].rsplit("/", 1)[-1] if args else "node"
    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog=(parameters_help + "\n\n" if parameters_help else "")
        + "Set parameters with: --ros-args -p name:=value  (or --params-file FILE.yaml)",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    try:
        check_params_files(args)  # before rcl parses the arguments: it reads each params file then
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    try:
        plain = remove_ros_args(args)
    except Exception as exc:  # RCLInvalidROSArgsError: e.g. '-p name:=' with no value
        print(f"{prog}: error: {ros_args_error(exc)}", file=sys.stderr)
        return 2
    parser.parse_args(plain[1:])

    stopping = {"term": False}

    def _term(_sig: int, _frm: object) -> None:
        stopping["term"] = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)
    keep_large_buffers_unless_disabled()  # no fresh pages for each received image (rpa_common.memory)
    try:
        rclpy.init(args=args)
    except Exception as exc:
        print(f"{prog}: error: {ros_args_error(exc)}", file=sys.stderr)
        return 2
    node = None
    rc = 0
    # A node rcl refused to create (e.g. DDS-Security unavailable) makes rclpy warn while it cleans up; the
    # refusal itself is the one line that matters.
    warnings.filterwarnings("ignore", message="Failed to fini rosout publisher", category=RuntimeWarning)
    try:
        node = factory()
        # At least 2 threads, so a long callback never blocks the others even on a 1-CPU computer.
        threads = max(2, os.cpu_count() or 1)
        executor = MultiThreadedExecutor(num_threads=threads) if multithreaded else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        rc = 2
    except (KeyboardInterrupt, ExternalShutdownException, NodeFinished):
        rc = 0
    except NodeFailed as exc:
        print(f"{prog}: failed: {exc}", file=sys.stderr)
        rc = 1
    except Exception as exc:
        refusal = security_refusal(exc) if node is None else ""
        if refusal:  # DDS-Security asked for, and the middleware cannot give it: a set-up fact, not a bug
            print(f"{prog}: error: {refusal}", file=sys.stderr)
            rc = 2
        elif rclpy.ok() and not stopping["term"]:
            raise  # not shutting down: a real fault, with its traceback
        else:
            print(f"{prog}: warning: while shutting down: {type(exc).__name__}: {exc}", file=sys.stderr)
            rc = 0
    finally:
        rc = _shut_down(prog, node, rclpy, rc)
    return rc


def _shut_down(prog: str, node: object, rclpy: object, rc: int) -> int:
    """The node's ``close()``, then destroy it and shut rclpy down, whatever happens meanwhile.

    A SIGINT is handled twice: rclpy's handler shuts the context down (spin returns) and Python's
    raises KeyboardInterrupt at some later bytecode; when that lands inside a slow ``close()`` (a
    bag being finished, a link being closed) it used to abort it and exit 1. From here on a signal
    only asks for what is already happening; a second one while closing still ends the process.
    """
    signals = {"n": 0}

    def _again(_sig: int, _frm: object) -> None:
        signals["n"] += 1
        if signals["n"] > 1:
            os._exit(130)  # a close that hangs: the user asked twice

    for attempt in range(3):  # a pending KeyboardInterrupt may fire while the handlers are swapped
        try:
            signal.signal(signal.SIGINT, _again)
            signal.signal(signal.SIGTERM, _again)
            break
        except KeyboardInterrupt:
            if attempt == 2:
                raise
    if node is not None:
        close = getattr(node, "close", None)
        if callable(close):
            try:
                close()
            except Exception as exc:
                print(f"{prog}: error while closing: {type(exc).__name__}: {exc}", file=sys.stderr)
                rc = rc or 1
        try:
            node.destroy_node()
        except Exception as exc:  # e.g. the context already gone: nothing left to release
            print(f"{prog}: warning: destroying the node: {type(exc).__name__}: {exc}", file=sys.stderr)
    try:
        if rclpy.ok():
            rclpy.try_shutdown()
    except Exception as exc:
        print(f"{prog}: warning: rclpy shutdown: {type(exc).__name__}: {exc}", file=sys.stderr)
    return rc


def check_params_files(args: Sequence[str]) -> None:
    """Each ``--params-file PATH`` must be a regular file of at most 1 MiB (:func:`read_user_bytes`): rcl
    would read a device without end, or block on a FIFO, before the node could say anything."""
    it = iter(args)
    for a in it:
        if a == "--params-file":
            read_user_bytes(next(it, ""), "params file")


def security_refusal(exc: BaseException) -> str:
    """One line for rcl's refusal to create a node with ROS_SECURITY_ENABLE=true (SROS2) that the middleware
    cannot honour (the PyPI Fast DDS has no security plugins, see docs/security.md); "" for anything else."""
    text = str(exc)
    if os.environ.get("ROS_SECURITY_ENABLE", "").lower() != "true" or "secur" not in text.lower():
        return ""
    reason = " ".join(text.split(", at /", maxsplit=1)[0].split()).removeprefix("error creating node: ")
    return (f"ROS_SECURITY_ENABLE=true (SROS2) but DDS-Security cannot start: {reason} (docs/security.md: "
            "DDS-Security needs ROS 2 from apt; unset ROS_SECURITY_ENABLE to run without it)")


def ros_args_error(exc: BaseException) -> str:
    """One readable line for rcl's argument errors (which carry a C file and line)."""
    text = str(exc).split(", at /")[0].replace("Error: error not set", "").strip().rstrip(".")
    text = text.removeprefix("Failed to parse ROS arguments: ")
    return (f"invalid ROS arguments: {text} (a parameter needs a value: -p name:=value; "
            "quote an empty string: -p name:=\"''\")")
