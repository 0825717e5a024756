"""Faults of a network camera (issue 9): an HTTP MJPEG stream that goes silent, drops and
comes back. The stream reader thread must survive its reconnect (it died there, killed by
rclpy's ``Logger severity cannot be changed`` raised from the event sink), and camera_node's
health must follow the frames: 0 fps with ``connected True`` is ERROR, not OK."""

from __future__ import annotations

import threading
import time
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


# ---- issue 22: a hostile MJPEG server --------------------------------------------------------------------
class _HostileServer:
    """An HTTP MJPEG server whose first ``hostile`` connections misbehave in one way (``mode``), after which
    it serves good 64x48 frames: ``endless`` (one part that never ends, 64 KiB chunks as fast as the socket
    takes them), ``announced`` (a part announcing 1 GiB), ``bomb`` (a 60000x60000 JPEG header)."""

    def __init__(self, mode: str, hostile: int = 1) -> None:
        import socket

        self.mode, self.hostile, self.connections, self.sent_bytes = mode, hostile, 0, 0
        self._stop = threading.Event()
        self._sock = socket.socket()
        self._sock.bind(("127.0.0.1", 0))
        self._sock.listen(8)
        self.url = f"http://127.0.0.1:{self._sock.getsockname()[1]}/stream.mjpg"
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._serve, args=(conn, self.connections <= self.hostile), daemon=True).start()

    def _serve(self, conn, hostile: bool) -> None:
        import numpy as np

        good = cv2.imencode(".jpg", np.full((48, 64, 3), 100, np.uint8))[1].tobytes()
        try:
            conn.recv(4096)
            conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n")
            if hostile and self.mode == "endless":
                conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\n\r\n\xff\xd8")
                chunk = b"\x00" * (64 << 10)
                while not self._stop.is_set():
                    conn.sendall(chunk)
                    self.sent_bytes += len(chunk)
            elif hostile and self.mode == "announced":
                conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: 1073741824\r\n\r\n" + good)
                self._stop.wait(10)
            else:
                jpg = good
                if hostile:  # the same small file, its SOF0 header saying 60000 x 60000
                    i = jpg.find(b"\xff\xc0")
                    jpg = jpg[:i + 5] + (60000).to_bytes(2, "big") * 2 + jpg[i + 9:]
                while not self._stop.is_set():
                    conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                 + str(len(jpg)).encode() + b"\r\n\r\n" + jpg + b"\r\n")
                    self._stop.wait(0.02)
        except OSError:
            pass
        finally:
            conn.close()

    def stop(self) -> None:
        self._stop.set()
        self._sock.close()


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


@pytest.mark.parametrize(("mode", "why"), [("endless", "over the 16 MiB limit"),
                                           ("announced", "1073741824 bytes announced"),
                                           ("bomb", "60000x60000 pixels")])
def test_a_hostile_mjpeg_frame_is_refused_within_the_limit_and_good_frames_follow(take_frames, rclpy_like_sink,
                                                                                 mode, why):
    """The issue: one endless frame drove camera_node to 1.3 GB RSS in each 5 s timeout cycle."""
    server = _HostileServer(mode)
    sink = rclpy_like_sink()
    src = StreamSource(server.url, fps=0, output=OutputFormat(encoding="bgr8"), on_event=sink,
                       reconnect_initial_s=0.05, reconnect_max_s=0.2, timeout_s=5.0)
    rss0, peak = _rss_mb(), 0.0
    try:
        src.open()
        deadline = time.monotonic() + 15
        while not any(why in m for m in sink.at("warning") + sink.at("error")) and time.monotonic() < deadline:
            peak = max(peak, _rss_mb() - rss0)
            time.sleep(0.02)
        events = sink.at("warning") + sink.at("error")
        assert any(why in m for m in events), events
        frames = take_frames(src, 5, timeout_s=10)       # the next connection serves good frames
        assert len(frames) == 5 and frames[0].image.shape == (48, 64, 3)
    finally:
        src.close()
        server.stop()
    print(f"hostile MJPEG ({mode}): {server.sent_bytes / 2**20:.0f} MiB sent, RSS grew at most {peak:.0f} MB")
    assert peak < 100, f"RSS grew {peak:.0f} MB"
    if mode == "endless":
        assert server.sent_bytes > 16 << 20                # it did send more than the limit
