"""Faults of a network camera (issue 9): an HTTP MJPEG stream that goes silent, drops and
comes back. The stream reader thread must survive its reconnect (it died there, killed by
rclpy's ``Logger severity cannot be changed`` raised from the event sink), and camera_node's
health must follow the frames: 0 fps with ``connected True`` is ERROR, not OK."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import cv2
import pytest
from rpa_common.testing import wait_for

from rpa_camera.camera_sources import OutputFormat, StreamSource
from rpa_camera.errors import CameraSourceError


@contextmanager
def _open_stream(mjpeg_server, take_frames, sink, frames: int,
                 max_restarts: int | None = None) -> Iterator[tuple[Any, StreamSource]]:
    """A started MJPEG server and a StreamSource on it (reporting to ``sink``), open, its first ``frames``
    frames taken; source closed and server stopped after."""
    server = mjpeg_server().start()
    src = StreamSource(server.url, fps=0, output=OutputFormat(encoding="mono8"), on_event=sink,
                       reconnect_initial_s=0.05, reconnect_max_s=0.2, timeout_s=2.0)
    if max_restarts is not None:
        src.MAX_THREAD_RESTARTS = max_restarts
    try:
        src.open()
        assert len(take_frames(src, frames)) == frames
        yield server, src
    finally:
        src.close()
        server.stop()


# ---- the source alone ----------------------------------------------------------------------------------
def test_stream_keeps_delivering_after_a_reconnect_with_an_rclpy_logger_as_sink(mjpeg_server, take_frames,
                                                                               rclpy_like_sink) -> None:
    sink = rclpy_like_sink()
    with _open_stream(mjpeg_server, take_frames, sink, 5) as (server, src):
        server.stop()  # "lost (read failed)": a warning through the sink
        assert wait_for(lambda: not src.snapshot().connected, 10.0)
        server.start()  # "reconnected": an info through the same call site -> ValueError in the sink
        after = take_frames(src, 10)
        s = src.snapshot()
        assert len(after) == 10, f"no frames after the reconnect: {s}"
        assert s.reconnects >= 1 and s.connected and not s.failed
        assert sink.raised >= 1  # the fault really happened, and the thread lived through it
        assert src._thread is not None and src._thread.alive


class _FailingCapture:
    """A capture whose read raises (an OpenCV backend error) ``n`` times, then delegates."""

    def __init__(self, cap, n: int) -> None:
        self.cap, self.n = cap, n

    def read(self):
        if self.n > 0:
            self.n -= 1
            raise cv2.error("injected backend failure")
        return self.cap.read()

    def release(self) -> None:
        self.cap.release()


def test_stream_reader_thread_restarts_after_an_exception_and_says_why(mjpeg_server, take_frames,
                                                                      rclpy_like_sink) -> None:
    sink = rclpy_like_sink()
    with _open_stream(mjpeg_server, take_frames, sink, 3) as (_, src):
        src._cap = _FailingCapture(src._cap, 1)
        after = take_frames(src, 10)
        s = src.snapshot()
        assert len(after) == 10, f"no frames after the reader raised: {s}"
        assert s.thread_errors == 1 and "injected backend failure" in s.last_error and not s.failed
        assert any("stream-reader thread failed" in m for lv, m in sink.items if lv == "error")


def test_stream_reader_that_keeps_failing_fails_the_source(mjpeg_server, take_frames, rclpy_like_sink) -> None:
    with _open_stream(mjpeg_server, take_frames, rclpy_like_sink(), 2, max_restarts=0) as (_, src):
        src._cap = _FailingCapture(src._cap, 100)

        def raised() -> bool:
            try:
                src.next_frame(0.1)
            except CameraSourceError as exc:
                return "gave up" in str(exc)
            return False

        assert wait_for(raised, 10.0), src.snapshot()


# ---- through camera_node -------------------------------------------------------------------------------
@pytest.mark.ros
def test_camera_node_stream_silent_is_error_and_recovers_after_a_reconnect(mjpeg_server) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
    from rpa_common.testing import node_process, ros_context
    from sensor_msgs.msg import Image

    server = mjpeg_server(fps=30).start()
    params = {"source": server.url, "fps": 0.0, "encoding": "mono8", "reconnect_initial_s": 0.1,
              "reconnect_max_s": 0.5, "stream_timeout_s": 4.0, "stall_timeout_s": 1.0}
    images: list[Image] = []
    diags: list = []
    try:
        with ros_context("faults_camera_stream") as node:
            node.create_subscription(Image, "camera/image_raw", images.append, SENSOR_QOS)
            node.create_subscription(DiagnosticArray, "/diagnostics",
                                     lambda m: diags.extend(s for s in m.status if s.name == "camera_node: camera"),
                                     RELIABLE_QOS)

            def values(st) -> dict[str, str]:
                return {kv.key: kv.value for kv in st.values}

            def status_since(i: int, pred) -> bool:
                return any(pred(st) for st in diags[i:])

            with node_process("rpa_camera", "camera_node", params=params) as proc:
                out = lambda: "\n".join(proc.output_lines)  # noqa: E731
                assert wait_for(lambda: len(images) >= 10, 30.0), out()
                assert wait_for(lambda: status_since(0, lambda s: s.level == DiagnosticStatus.OK), 10.0), out()

                # 1. the camera stalls, the connection stays up: 0 fps with "connected True" is ERROR
                mark = len(diags)
                server.silent.set()
                assert wait_for(lambda: status_since(mark, lambda s: s.level == DiagnosticStatus.ERROR
                                                     and values(s).get("connected") == "True"), 10.0), out()
                err = next(s for s in diags[mark:] if s.level == DiagnosticStatus.ERROR)
                assert "no frames for" in err.message

                # 2. the stream drops (read fails), 3. comes back on the same port: frames flow again
                server.stop()
                server.silent.clear()
                server.start()
                n = len(images)
                assert wait_for(lambda: len(images) >= n + 10, 30.0), out()
                mark = len(diags)
                assert wait_for(lambda: status_since(mark, lambda s: s.level == DiagnosticStatus.OK
                                                     and int(values(s).get("reconnects", 0)) >= 1), 10.0), out()
                last = values(diags[-1])
                assert last["capture thread errors"] == "0" and last.get("thread errors", "0") == "0"
                assert proc.poll() is None
            assert "Logger severity" not in out() and "Traceback" not in out(), out()
            assert any("reconnected" in line for line in proc.output_lines), out()
    finally:
        server.stop()
