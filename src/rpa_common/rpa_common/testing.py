"""Helpers for the suite's ROS graph tests (real processes, real rclpy).

Tests run under ``./rpa test``, which sets a test-only ``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from rpa_common.names import DIAGNOSTICS


def resolve(package: str, executable: str) -> str:
    """``<prefix>/lib/<package>/<executable>``, found through the ament index like ``ros2 run``."""
    from rpa_common.ros2run import resolve_executable

    return str(resolve_executable(package, executable))


@contextmanager
def node_process(package: str, executable: str, args: Sequence[str] = (),
                 params: dict[str, Any] | None = None, env: dict[str, str] | None = None,
                 stop_timeout_s: float = 10.0) -> Iterator[subprocess.Popen]:
    """Start a node in its own process; SIGINT and reap it on exit (kill if it hangs)."""
    from rpa_common.ros2run import ros_value

    cmd = [resolve(package, executable), *args]
    if params:
        cmd += ["--ros-args"] + [x for k, v in params.items() for x in ("-p", f"{k}:={ros_value(v)}")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, **(env or {})})
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    proc.output_lines = lines  # type: ignore[attr-defined]
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(stop_timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        reader.join(2)


@contextmanager
def ros_context(name: str = "rpa_test", domain_id: int | None = None) -> Iterator[Any]:
    """An rclpy context + node + executor spinning in a background thread (in ``domain_id`` when given,
    e.g. to watch processes started with their own ``ROS_DOMAIN_ID``)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t = threading.Thread(target=ex.spin, daemon=True)
    t.start()
    try:
        yield node
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        t.join(5)


def set_parameters(node: Any, target: str, values: dict[str, Any], timeout_s: float = 20.0) -> list[Any]:
    """Set ``values`` on the node named ``target`` as ``ros2 param set`` does: a call to its
    ``<target>/set_parameters`` service (rcl_interfaces/srv/SetParameters) from ``node``, which
    must be spinning (:func:`ros_context`). Returns the SetParametersResult of each value."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = node.create_client(SetParameters, f"{target.rstrip('/')}/set_parameters")
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f"no service {target}/set_parameters after {timeout_s} s")
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        future = client.call_async(req)
        if not wait_for(future.done, timeout_s):
            raise TimeoutError(f"{target}/set_parameters did not answer in {timeout_s} s")
        return list(future.result().results)
    finally:
        node.destroy_client(client)


def call_service(client: Any, request: Any, timeout_s: float = 30.0) -> Any:
    """Call a service from a node that spins in the background (:func:`ros_context`) and wait for its
    answer; ``TimeoutError`` naming the service when none comes in ``timeout_s`` (a ceiling: a
    quick answer returns at once)."""
    future = client.call_async(request)
    if not wait_for(future.done, timeout_s):
        raise TimeoutError(f"no answer from {client.srv_name} in {timeout_s} s")
    return future.result()


def watch_diagnostics(node: Any, name: str) -> dict[str, str]:
    """The key/values of the /diagnostics status called ``name`` (``"<node>: <name>"``, e.g.
    ``"recorder: recorder"``), kept up to date from ``node``'s executor: a node's state as the
    graph shows it, for tests that wait until something is ready (never its log text)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from rpa_common.qos import RELIABLE_QOS

    values: dict[str, str] = {}

    def on_diagnostics(msg: Any) -> None:
        for st in msg.status:
            if st.name == name:
                values.update({kv.key: kv.value for kv in st.values})  # keys only ever added: safe to read
    node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_diagnostics, RELIABLE_QOS)
    return values


class DiagnosticsWatch:
    """The latest /diagnostics status whose name starts with ``prefix`` (e.g. ``"mavlink_bridge"``), as
    ``node``'s executor receives it: ``level``, ``message`` and ``values`` (replaced by each status, so a
    key the node stops sending goes away; :func:`watch_diagnostics` keeps every key it saw)."""

    def __init__(self, node: Any, prefix: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from rpa_common.qos import RELIABLE_QOS

        self.prefix = prefix
        self.level: int | None = None
        self.message = ""
        self.values: dict[str, str] = {}
        node.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_diagnostics, RELIABLE_QOS)

    def _on_diagnostics(self, msg: Any) -> None:
        for st in msg.status:
            if st.name.startswith(self.prefix):
                self.level, self.message = st.level, st.message
                self.values = {kv.key: kv.value for kv in st.values}

    def counter(self, key: str) -> int:
        """A counter of the status (0 before it is first reported)."""
        return int(self.values.get(key, "0"))


def free_port(kind: int | None = None) -> int:
    """A loopback port (UDP by default; ``socket.SOCK_STREAM`` for TCP) that was free a moment ago:
    bind to 0, read it, release it."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind is None else kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], bool], timeout_s: float, interval_s: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout_s`` passes; return its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return bool(predicate())
