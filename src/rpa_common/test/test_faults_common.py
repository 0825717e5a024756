"""Faults in the shared node kit (issue 9): logging that raised, threads that died, health
that stayed OK while nothing flowed, and a traceback for a bad ROS argument."""

import io
import subprocess
import sys
import threading
import time

import pytest
from rpa_common.log import SafeLog, Throttle, message_kind
from rpa_common.testing import wait_for
from rpa_common.workers import Worker


class _FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# ---- logging -------------------------------------------------------------------------------------
@pytest.mark.ros
def test_one_helper_logging_at_every_severity_through_rclpy_never_raises():
    """The camera's fault: one call site forwarding several severities made rclpy raise
    'Logger severity cannot be changed between calls'. Reproduce it with rclpy itself, then
    show SafeLog does the same job without raising."""
    import rclpy
    from rclpy.logging import get_logger

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        raw = get_logger("faults_raw")

        def forward(level: str, message: str) -> None:  # the old camera_node._on_event shape
            {"info": raw.info, "warning": raw.warning}[level](message)

        forward("info", "first")
        with pytest.raises(ValueError, match="severity cannot be changed"):
            forward("warning", "second")

        log = SafeLog(get_logger("faults_safe"), period_s=0.0)
        errors: list[BaseException] = []

        def worker() -> None:
            try:
                for i in range(60):
                    log.log(("info", "warning", "error", "debug")[i % 4], f"event {i}")
            except BaseException as exc:
                errors.append(exc)

        threads = [threading.Thread(target=worker) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert errors == [] and log.failures == 0
    finally:
        rclpy.shutdown(context=ctx)


def test_safelog_survives_a_backend_that_raises_and_says_so_on_stderr():
    class Broken:
        def info(self, m): raise RuntimeError("context is shut down")
        warning = error = debug = info

    err = io.StringIO()
    log = SafeLog(Broken(), stream=err)
    assert log.warning("pose dropped: stale") is True
    assert log.failures == 1
    assert "pose dropped: stale" in err.getvalue() and "context is shut down" in err.getvalue()


def test_throttle_is_per_kind_and_counts_what_it_held_back():
    clock = _FakeClock()
    th = Throttle(2.0, clock=clock)
    assert th.allow("a") and th.allow("b")
    assert not th.allow("a") and not th.allow("a")
    clock.t = 2.5
    assert th.take_suppressed("a") == 2 and th.allow("a")
    assert message_kind("dropped 3 frames in 0.5 s") == message_kind("dropped 17 frames in 12.25 s")
    assert message_kind("stale") != message_kind("non-finite")


def test_safelog_keys_throttle_each_reason_on_its_own():
    lines = []

    class Rec:
        def warning(self, m): lines.append(m)
        info = error = debug = warning

    log = SafeLog(Rec(), period_s=60.0)
    for reason in ("stale", "non_finite", "stale", "bad_covariance", "non_finite", "beyond_float32"):
        log.warning(f"pose dropped: {reason}", key=reason)
    assert lines == ["pose dropped: stale", "pose dropped: non_finite", "pose dropped: bad_covariance",
                     "pose dropped: beyond_float32"]
    assert log.warning("always", throttle=False) and log.warning("always", throttle=False)
    assert lines[-2:] == ["always", "always"]


# ---- workers -------------------------------------------------------------------------------------
def test_worker_reports_every_exception_and_restarts():
    runs, reports = [], []

    def target(stop: threading.Event) -> None:
        runs.append(1)
        if len(runs) < 3:
            raise ValueError(f"boom {len(runs)}")
        stop.wait(30)

    w = Worker("t", target, on_error=lambda exc, n: reports.append((str(exc), n)), backoff_s=0.01).start()
    try:
        assert wait_for(lambda: len(runs) == 3, 10)
        assert reports == [("boom 1", 0), ("boom 2", 1)]
        assert w.alive and w.restarts == 2 and w.errors == 2 and "ValueError: boom 2" in w.last_error
    finally:
        w.stop()
    assert not w.alive


def test_worker_gives_up_after_max_restarts_and_calls_on_give_up():
    gave_up = []
    w = Worker("t", lambda stop: 1 / 0, on_give_up=gave_up.append, backoff_s=0.001, max_restarts=2).start()
    assert wait_for(lambda: bool(gave_up), 10)
    assert w.gave_up and w.restarts == 2 and isinstance(gave_up[0], ZeroDivisionError)
    assert wait_for(lambda: not w.alive, 5)


def test_worker_restart_budget_starts_again_after_a_healthy_run():
    runs, gave_up = [], []

    def target(stop):
        runs.append(1)
        if len(runs) % 2 == 0:
            time.sleep(0.05)  # a healthy stretch (healthy_s below) before the next failure
        raise OSError(f"glitch {len(runs)}")

    w = Worker("t", target, on_give_up=gave_up.append, backoff_s=0.001, max_backoff_s=0.001,
               healthy_s=0.04, max_restarts=2).start()
    try:
        assert wait_for(lambda: len(runs) >= 12, 10), runs
        assert not gave_up and w.restarts >= 11 and w.consecutive <= 2
    finally:
        w.stop()


def test_worker_whose_reporter_raises_still_restarts():
    runs = []

    def target(stop):
        runs.append(1)
        if len(runs) == 1:
            raise OSError("device gone")
        stop.wait(30)

    def bad_reporter(exc, n):
        raise RuntimeError("reporter broke")

    w = Worker("t", target, on_error=bad_reporter, backoff_s=0.001).start()
    try:
        assert wait_for(lambda: len(runs) == 2, 10)
    finally:
        w.stop()


# ---- health follows the data ---------------------------------------------------------------------
@pytest.mark.ros
def test_diagnostics_turn_error_when_a_flow_stops_and_ok_when_it_resumes():
    import rclpy
    from rpa_common.diagnostics import ERROR, OK, Diagnostics

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("flow", context=ctx)
        diag = Diagnostics(node, "unit", period_s=60.0)
        diag.status(OK, "connected")
        now = [1000.0]
        diag.clock = lambda: now[0]
        diag.expect_flow("frames", 0.2, "frames")
        diag.count("frames")
        assert diag.flow_problem(1000.1) == (OK, "")
        level, msg = diag.flow_problem(1000.5)
        assert level == ERROR and msg.startswith("no frames for 0.5")  # from the last count, not a publish
        now[0] = 1000.5
        st = diag.snapshot()  # "connected" alone is not health
        assert st.level == ERROR and "no frames" in st.message
        diag.count("frames", 3)
        assert diag.flow_problem() == (OK, "")
        assert diag.snapshot().level == OK
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.ros
def test_diagnostics_keep_publishing_under_use_sim_time_when_clock_stops():
    """Health must still go out when /clock pauses (the sim died): the timer is on the steady clock."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rpa_common.diagnostics import ERROR, Diagnostics
    from rpa_common.qos import RELIABLE_QOS
    from rpa_common.testing import ros_context

    with ros_context("diag_sim_listener") as listener:
        got = []
        listener.create_subscription(DiagnosticArray, "/diagnostics", got.append, RELIABLE_QOS)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node("diag_sim", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)])
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t = threading.Thread(target=ex.spin, daemon=True)
        t.start()
        try:
            diag = Diagnostics(node, "sim", period_s=0.2)
            diag.expect_flow("frames", 0.3, "frames")
            # No /clock is ever published: a ROS-clock timer would never fire.
            assert wait_for(lambda: any(s.name == "diag_sim: sim" and s.level == ERROR
                                        for m in got for s in m.status), 15)
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            t.join(5)


# ---- a bad ROS argument is one line, exit 2 -------------------------------------------------------
@pytest.mark.ros
def test_empty_parameter_value_is_one_line_and_exit_2():
    from rpa_common.testing import resolve

    exe = resolve("rpa_sensor_quality", "sensor_quality_node")
    r = subprocess.run([exe, "--ros-args", "-p", "source:="], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "invalid ROS arguments" in lines[0] and "source:=" in lines[0]


@pytest.mark.ros
def test_sros2_asked_for_without_dds_security_is_one_line_and_exit_2(tmp_path):
    """Issue 22: ROS_SECURITY_ENABLE=true with the PyPI Fast DDS (no security plugins) was an RCLError
    traceback. rcl's own INFO line about the keystore stays; the refusal is our one error line."""
    import os

    from rpa_common.testing import resolve

    (tmp_path / "enclaves" / "rpa").mkdir(parents=True)
    env = {**os.environ, "ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce",
           "ROS_SECURITY_KEYSTORE": str(tmp_path)}
    r = subprocess.run([resolve("rpa_vision_bringup", "flight_monitor"), "--ros-args", "--enclave", "/rpa"],
                       capture_output=True, text=True, timeout=60, env=env)
    lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip() and not ln.startswith("[INFO]")]
    if r.returncode == 0:
        pytest.skip("this middleware has DDS-Security: nothing to refuse")
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr
    assert lines[0].startswith("flight_monitor: error: ROS_SECURITY_ENABLE=true (SROS2) but DDS-Security cannot "
                               "start: "), lines[0]


def test_cli_main_turns_file_exists_into_one_line(capsys):
    from rpa_common.cli import cli_main

    def fn(argv):
        raise FileExistsError(17, "File exists", "/tmp/out")

    assert cli_main(fn, prog="analyze_flight") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["analyze_flight: error: File exists: /tmp/out"]


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


_LATE_SIGINT_NODE = '''
import os, signal, sys, time
from rclpy.node import Node
from rpa_common.node_main import run_node

class N(Node):
    def __init__(self):
        super().__init__("late_sigint")
        self.create_timer(0.05, self.done)

    def done(self):
        raise KeyboardInterrupt  # as if Ctrl-C stopped spinning

    def close(self):
        os.kill(os.getpid(), signal.SIGINT)  # the same signal's late Python-level handler, mid-close
        t = time.monotonic()
        while time.monotonic() - t < 0.3:
            sum(range(100))
        print("closed cleanly", flush=True)

sys.exit(run_node(N, "late SIGINT"))
'''


@pytest.mark.ros
def test_a_signal_landing_inside_close_does_not_abort_it_or_fail_the_exit(tmp_path):
    """Seen in CI and the soak: a node stopped with SIGINT exited 1 when the signal's KeyboardInterrupt
    landed inside its slow close() (the recorder finishing its bag, the bridge closing its link)."""
    script = tmp_path / "late.py"
    script.write_text(_LATE_SIGINT_NODE)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "closed cleanly" in r.stdout and "Traceback" not in r.stderr


_SHUTDOWN_RACE_NODE = '''
import sys
import rclpy
from rclpy.node import Node
from rpa_common.node_main import run_node

SHUT_DOWN_FIRST = sys.argv[1] == "after_shutdown"

class N(Node):
    def __init__(self):
        super().__init__("shutdown_race")
        self.create_timer(0.05, self.tick)

    def tick(self):
        if SHUT_DOWN_FIRST:
            rclpy.try_shutdown()  # as SIGINT's handler does, just before a scheduled callback runs
        # what rclpy raises when that callback meets an rcl handle that is already gone
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    def close(self):
        print("closed", flush=True)

sys.exit(run_node(N, "shutdown race", argv=sys.argv[:1]))
'''


@pytest.mark.ros
@pytest.mark.parametrize("when, rc", [("after_shutdown", 0), ("while_running", 1)])
def test_an_exception_out_of_spin_is_clean_only_once_shutdown_has_begun(tmp_path, when, rc):
    """Seen in `./rpa sim --trajectory landing`: the bridge exited 1 with a pybind11 traceback as the
    flight stopped it (rclpy's shutdown race, ros/joint_state_publisher#117). During shutdown it is
    one warning line and exit 0; while the node runs the same exception is a fault: traceback, exit 1."""
    script = tmp_path / "race.py"
    script.write_text(_SHUTDOWN_RACE_NODE)
    r = subprocess.run([sys.executable, str(script), when], capture_output=True, text=True, timeout=60)
    assert r.returncode == rc, r.stdout + r.stderr
    assert "closed" in r.stdout  # close() runs either way
    if rc == 0:
        assert "Traceback" not in r.stderr
        assert "warning: while shutting down: RuntimeError: Unable to convert call argument" in r.stderr
    else:
        assert "Traceback" in r.stderr and "Unable to convert call argument" in r.stderr


def test_a_flow_that_stopped_escalates_to_error_but_one_not_started_stays_warn():
    import rclpy
    from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("flow2", context=ctx)
        diag = Diagnostics(node, "unit", period_s=60.0)
        t0 = 1000.0
        now = [t0]
        diag.clock = lambda: now[0]
        diag.expect_flow("sent", 1.0, "poses sent", WARN, error_after_s=2.0)
        assert diag.flow_problem(t0 + 5.0) == (WARN, "no poses sent for 5.0 s")  # never sent: waiting, not lost
        now[0] = t0 + 5.1
        diag.count("sent")
        assert diag.flow_problem(t0 + 5.1) == (OK, "")
        assert diag.flow_problem(t0 + 6.5)[0] == WARN   # 1.4 s without a pose
        level, msg = diag.flow_problem(t0 + 7.2)        # 2.1 s: the vision has stopped
        assert level == ERROR and msg == "no poses sent for 2.1 s"
        now[0] = t0 + 7.3
        diag.count("sent")
        assert diag.flow_problem(t0 + 7.3) == (OK, "")
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
