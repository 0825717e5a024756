"""Issue 9, sensor quality, through sensor_quality_node in a real rclpy graph: sizes refused before the node
allocates them, non-finite results answered as success=false, the tasks capped and counted in /diagnostics,
and a long /envelope that no longer holds up /point."""

from __future__ import annotations

import threading
import time

import pytest
from rpa_common.testing import call_service, node_process, ros_context, wait_for

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def graph(sq_clients):
    with node_process("rpa_sensor_quality", "sensor_quality_node") as proc, ros_context("sq_fault_client") as node:
        clients = sq_clients(node)
        yield proc, clients, node
        assert proc.poll() is None, "".join(proc.output_lines)


def _peak_rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    raise AssertionError("no VmHWM in /proc/<pid>/status")


def test_huge_grid_is_refused_before_the_node_allocates_it(graph, envelope_request):
    # Was: np.linspace over 100 million altitudes (800 MB in the node) before "exceeds the limit".
    proc, clients, _ = graph
    assert call_service(clients["envelope"], envelope_request()).success  # warm: the normal working set is in VmHWM
    before = _peak_rss_kb(proc.pid)
    res = call_service(clients["envelope"], envelope_request(altitude_steps=100_000_000, ground_range_min_m=0.0,
                                                             ground_range_max_m=0.0, ground_range_steps=1))
    grown_mb = (_peak_rss_kb(proc.pid) - before) / 1024
    assert grown_mb < 50, f"the node's peak memory grew by {grown_mb:.0f} MB to refuse the request"
    assert not res.success and "altitude steps 100000000 exceed the limit" in res.message, res.message
    res = call_service(clients["envelope"],
                       envelope_request(altitude_steps=4_000_000_000, ground_range_steps=4_000_000_000))
    assert not res.success and "exceed the limit" in res.message, res.message
    assert (_peak_rss_kb(proc.pid) - before) / 1024 < 50


TINY_FOV = {"camera_id": "", "image_width_px": 5472, "image_height_px": 3648, "hfov_deg": 1e-300}


@pytest.mark.parametrize("service", ["envelope", "point", "size"])
def test_hfov_1e_300_is_success_false_with_a_reason(graph, service, envelope_request, point_request, size_request):
    # Was: "internal error: ZeroDivisionError('float division by zero')".
    _, clients, _ = graph
    make = {"envelope": envelope_request, "point": point_request, "size": size_request}[service]
    res = call_service(clients[service], make(**TINY_FOV))
    assert not res.success
    assert "hfov_deg must be at least" in res.message and "internal error" not in res.message, res.message


@pytest.mark.parametrize(("service", "fields"), [
    ("point", {"altitude_m": 1e300}),
    ("point", {"ground_range_m": 1e300}),
    ("size", {"altitude_m": 1e300}),
    ("envelope", {"altitude_max_m": 1e300}),
], ids=["point-altitude", "point-ground-range", "size", "envelope"])
def test_altitude_1e300_is_success_false_not_gsd_inf(graph, service, fields, envelope_request, point_request,
                                                     size_request):
    # Was: success=true with gsd_avg_m inf.
    _, clients, _ = graph
    make = {"envelope": envelope_request, "point": point_request, "size": size_request}[service]
    res = call_service(clients[service], make(**fields))
    assert not res.success and "must be at most 1e+07 m" in res.message, res.message


def test_100000_tasks_are_refused_at_once_and_counted(graph, envelope_request, point_request):
    # Was: accepted, and the node was blocked for 4 s computing them.
    from diagnostic_msgs.msg import DiagnosticArray
    from rpa_common.qos import RELIABLE_QOS

    _, clients, node = graph
    seen: list[dict[str, str]] = []
    lock = threading.Lock()

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("sensor_quality"):
                with lock:
                    seen.append({kv.key: kv.value for kv in st.values})

    sub = node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
    try:
        n = 100_000  # on a 2 x 2 grid: 400 000 points, within the grid limit, so only the task cap refuses it
        t0 = time.monotonic()
        res = call_service(clients["envelope"], envelope_request(
            tasks=[f"t{i}" for i in range(n)], n50_cycles=[1.0] * n, altitude_min_m=1.0, altitude_max_m=2.0,
            altitude_steps=2, ground_range_min_m=0.0, ground_range_max_m=1.0, ground_range_steps=2))
        dt = time.monotonic() - t0
        assert dt < 2.0, f"the node took {dt:.1f} s over a request for {n} tasks"
        assert not res.success and "100000 tasks requested; at most 32" in res.message, res.message
        res = call_service(clients["point"], point_request(tasks=[f"t{i}" for i in range(40)], n50_cycles=[1.0] * 40))
        assert not res.success and "40 tasks requested; at most 32" in res.message, res.message

        def counted() -> bool:
            with lock:
                last = seen[-1] if seen else {}
            return int(last.get("envelope rejected", 0)) >= 1 and int(last.get("point rejected", 0)) >= 1

        assert wait_for(counted, 10.0), f"rejections not in /diagnostics: {seen[-1:] or 'nothing received'}"
    finally:
        node.destroy_subscription(sub)


def test_a_point_call_answers_promptly_while_a_long_envelope_runs(sq_clients, envelope_request, point_request):
    # Was: one single-threaded executor; a /point call waited 5.2 s behind a 100000-task /envelope.
    n = 50_000  # ~5 s of mostly pure-Python work per envelope (it holds the GIL, the worst case for threads)
    with node_process("rpa_sensor_quality", "sensor_quality_node", args=["--ros-args", "-r", "__ns:=/sq_busy"],
                      params={"max_tasks": n, "max_grid_points": 4 * n}) as proc, \
            ros_context("sq_concurrency_client") as node:
        clients = sq_clients(node, "/sq_busy/sensor_quality")  # apart from the module's node with the defaults
        assert call_service(clients["point"], point_request()).success
        big = envelope_request(tasks=[f"t{i}" for i in range(n)], n50_cycles=[1.0 + 1e-5 * i for i in range(n)],
                               altitude_min_m=1.0, altitude_max_m=2.0, altitude_steps=2,
                               ground_range_min_m=0.0, ground_range_max_m=1.0, ground_range_steps=2)
        t0 = time.monotonic()
        env_future = clients["envelope"].call_async(big)
        latencies = []  # of the point calls sent while the envelope was still pending
        while not env_future.done() and time.monotonic() - t0 < 120.0:
            t1 = time.monotonic()
            fut = clients["point"].call_async(point_request())
            assert wait_for(fut.done, 60.0), "a /point call got no answer"
            latencies.append(time.monotonic() - t1)
            assert fut.result().success, fut.result().message
        assert wait_for(env_future.done, 60.0), "the big /envelope got no answer"
        env_s = time.monotonic() - t0
        res = env_future.result()
        assert res.success, res.message
        assert len(res.tasks) == n
        worst = max(latencies)
        print(f"envelope {env_s:.2f} s; {len(latencies)} point calls meanwhile, worst {worst * 1e3:.0f} ms")
        assert env_s > 1.0, f"the envelope took only {env_s:.2f} s; the test needs a long one"
        assert worst < min(1.0, env_s / 3), (
            f"a /point call waited {worst:.2f} s while a {env_s:.1f} s /envelope ran "
            f"({len(latencies)} calls, median {sorted(latencies)[len(latencies) // 2] * 1e3:.0f} ms)")
        assert len(latencies) >= 3, f"only {len(latencies)} point calls fitted into {env_s:.1f} s"
        assert proc.poll() is None
