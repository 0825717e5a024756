"""A small process runner: the bring-up's stand-in for ``ros2 launch``.

``launch``/``launch_ros`` are not available from PyPI, so the bring-up starts each
node as its own process, resolved exactly like ``ros2 run`` (ament index prefix,
then ``lib/<pkg>/<exe>``), prefixes every output line with the process name, and
stops them all with SIGINT (then SIGKILL after a grace period) in reverse order.
No rclpy import here.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO


@dataclass
class ProcessSpec:
    """One process to start: a package executable with ROS parameters and arguments."""

    name: str
    package: str
    executable: str
    params: Mapping[str, Any] = field(default_factory=dict)
    args: Sequence[str] = ()
    remaps: Mapping[str, str] = field(default_factory=dict)
    env: Mapping[str, str] = field(default_factory=dict)
    ros_args: Sequence[str] = ()  # extra ROS arguments, e.g. ("--params-file", "x.yaml")

    def command(self) -> list[str]:
        from rpa_common.ros2run import resolve_executable, ros_value

        cmd = [str(resolve_executable(self.package, self.executable)), *self.args]
        ros: list[str] = ["-r", f"__node:={self.name}", *self.ros_args]
        for k, v in self.params.items():
            ros += ["-p", f"{k}:={ros_value(v)}"]
        for a, b in self.remaps.items():
            ros += ["-r", f"{a}:={b}"]
        return [*cmd, "--ros-args", *ros]


def _libc_prctl():
    try:
        import ctypes

        return ctypes.CDLL("libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _libc_prctl()  # looked up in the parent: the child between fork and exec only calls it


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM it when the runner dies (even by SIGKILL), so a killed bring-up
    leaves no orphaned nodes behind (Linux prctl PR_SET_PDEATHSIG; a no-op elsewhere)."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


class Runner:
    """Start processes, relay their output, stop them cleanly."""

    def __init__(self, out: TextIO = sys.stdout, quiet: Sequence[str] = ()) -> None:
        self.out = out
        self.quiet = set(quiet)
        self.procs: list[tuple[ProcessSpec, subprocess.Popen]] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self.captured: dict[str, list[str]] = {}

    def start(self, spec: ProcessSpec) -> subprocess.Popen:
        proc = subprocess.Popen(spec.command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1", **spec.env}, start_new_session=True,
                                preexec_fn=_die_with_parent)  # noqa: PLW1509 - one C call, no Python locks
        self.procs.append((spec, proc))
        self.captured[spec.name] = []
        t = threading.Thread(target=self._relay, args=(spec.name, proc), daemon=True)
        t.start()
        self._threads.append(t)
        return proc

    def _relay(self, name: str, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in iter(proc.stdout.readline, ""):
            self.captured[name].append(line.rstrip("\n"))
            if name not in self.quiet:
                with self._lock:
                    self.out.write(f"[{name}] {line}")
                    self.out.flush()

    def failed(self) -> list[tuple[str, int]]:
        """Processes that have already exited, with their exit codes."""
        return [(s.name, p.returncode) for s, p in self.procs if p.poll() is not None]

    def wait_any(self, timeout_s: float) -> list[tuple[str, int]]:
        """Sleep up to ``timeout_s``; return early (with the list) once any process exits."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            done = self.failed()
            if done:
                return done
            time.sleep(0.1)
        return []

    def stop(self, grace_s: float = 8.0) -> dict[str, int]:
        codes: dict[str, int] = {}
        for _spec, proc in reversed(self.procs):
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for spec, proc in reversed(self.procs):
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
            codes[spec.name] = proc.returncode
        for t in self._threads:
            t.join(2)
        return codes

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
