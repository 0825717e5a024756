"""Faults of the simulated camera source (issue 9), without ROS: its render thread never dies silently.

``rclpy_like_sink`` (rpa_camera's test conftest, shared through this folder's conftest.py) raises as
rclpy's logger does when one call site logs at a second severity, so these tests reproduce the fault itself.
"""

from __future__ import annotations

from rpa_common.testing import wait_for

from rpa_camera.camera_sources import SourceConfig, open_source
from rpa_camera.errors import CameraSourceError


# ---- the simulated camera's render thread --------------------------------------------------------------
def _sim(sink, **sim) -> object:
    cfg = SourceConfig("sim", fps=30, width=160, height=90, encoding="mono8",
                       options={"timing": "sim_time", "supersampling": 1, **sim})
    return open_source(cfg, on_event=sink)


def test_sim_render_thread_survives_a_sink_that_raises_at_a_second_severity(take_frames, rclpy_like_sink) -> None:
    sink = rclpy_like_sink()
    src = _sim(sink)
    try:
        assert len(take_frames(src, 3)) == 3
        src._count_drops(1, "test: skipped")  # a warning from the render side after open()'s info
        src._error("sim: a test error", "error")
        got = take_frames(src, 5)
        assert len(got) == 5 and src.snapshot().thread_errors == 0
        assert sink.raised >= 1 and src.on_event.failures >= 1  # raised, and was contained
    finally:
        src.close()


def test_sim_drop_warnings_are_throttled_and_the_count_stays_exact() -> None:
    """Dropped ticks are all counted; the "cannot keep up" event comes once per period (rpa_common's
    Throttle, on a fake clock here), each one with the running total."""
    from rpa_common.log import Throttle

    from rpa_sim.camera_source import DROP_WARNING_PERIOD_S

    events: list[tuple[str, str]] = []
    src = _sim(lambda level, message: events.append((level, message)))
    try:
        t = [0.0]
        src._drop_warnings = Throttle(DROP_WARNING_PERIOD_S, clock=lambda: t[0])
        n0 = len(events)
        for k in range(12):  # one drop every second for 12 s: warnings at 0, 5 and 10 s
            t[0] = float(k)
            src._count_drops(1, "test: skipped")
        warned = [m for _, m in events[n0:] if "cannot keep up" in m]
        assert len(warned) == 3 and src.snapshot().drops >= 12
        totals = [int(m.split(" dropped so far")[0].rsplit(" ", 1)[1]) for m in warned]
        assert [n - totals[0] for n in totals] == [0, 5, 10]
    finally:
        src.close()


def test_sim_render_thread_restarts_after_an_exception_and_says_why(take_frames, rclpy_like_sink) -> None:
    sink = rclpy_like_sink()
    src = _sim(sink)
    calls = {"n": 0}
    real_put = src._queue.put

    def put_failing_once(item, timeout=None):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("injected render-side failure")
        return real_put(item, timeout=timeout)

    src._queue.put = put_failing_once
    try:
        got = take_frames(src, 8)
        assert len(got) == 8, "frames stopped after the render thread raised"
        s = src.snapshot()
        assert s.thread_errors == 1 and not s.failed
        assert "injected render-side failure" in s.last_error
        assert any("sim-render thread failed" in m and "RuntimeError" in m for _, m in sink.items)
        ks = [f.index for f in got]
        assert ks == sorted(set(ks))  # it goes on with later ticks, never repeats one
    finally:
        src.close()


def test_sim_render_thread_that_keeps_failing_fails_the_source(rclpy_like_sink) -> None:
    src = _sim(rclpy_like_sink())
    src.MAX_THREAD_RESTARTS = 1

    def always_fails(item, timeout=None):
        raise RuntimeError("renderer broken for good")

    src._queue.put = always_fails
    try:
        def raised() -> bool:
            try:
                src.next_frame(0.1)
            except CameraSourceError as exc:
                return "gave up" in str(exc) and "renderer broken for good" in str(exc)
            return False

        assert wait_for(raised, 15.0), src.snapshot()
        assert src.snapshot().thread_errors == 2
    finally:
        src.close()
