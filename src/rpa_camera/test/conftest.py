"""Shared by rpa_camera's tests: a local HTTP MJPEG camera, and an event sink that raises as rclpy's logger
did. Fixtures, because pytest's importlib mode keeps test modules from importing each other."""

from __future__ import annotations

import http.server
import socketserver
import threading
import time

import cv2
import numpy as np
import pytest


class MjpegServer:
    """multipart/x-mixed-replace JPEG stream on 127.0.0.1, as Wi-Fi drone cameras serve. Each frame's
    grey level encodes its number (mod 50, times 5), so a client can tell frames apart.
    ``silent`` holds the connection open but sends nothing (a stalled camera). ``start()`` again after
    ``stop()`` serves on the same port; handlers of the old run have ended (each run has its own stop event)."""

    def __init__(self, port: int = 0, fps: float = 50.0) -> None:
        self.port = port
        self.fps = fps
        self.sent = 0
        self.silent = threading.Event()
        self._stopping = threading.Event()
        self._server: socketserver.TCPServer | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/stream.mjpg"

    def start(self) -> MjpegServer:
        owner = self
        stopping = self._stopping = threading.Event()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                try:
                    while not stopping.is_set():
                        if owner.silent.is_set():
                            stopping.wait(0.05)
                            continue
                        img = np.full((48, 64, 3), (owner.sent % 50) * 5, np.uint8)
                        jpg = cv2.imencode(".jpg", img)[1].tobytes()
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                         + str(len(jpg)).encode() + b"\r\n\r\n" + jpg + b"\r\n")
                        owner.sent += 1
                        stopping.wait(1.0 / owner.fps)
                except OSError:
                    pass

            def log_message(self, *args: object) -> None:
                pass

        class Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
            daemon_threads = True
            allow_reuse_address = True

        self._server = Server(("127.0.0.1", self.port), Handler)
        self.port = self._server.server_address[1]
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        return self

    def stop(self) -> None:
        self._stopping.set()  # ends the streaming handlers: clients see the stream end
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None


@pytest.fixture
def mjpeg_server():
    """``mjpeg_server(port=0, fps=50.0)``: a new :class:`MjpegServer`, not started yet; every one made is
    stopped when the test ends."""
    made: list[MjpegServer] = []

    def make(port: int = 0, fps: float = 50.0) -> MjpegServer:
        made.append(MjpegServer(port, fps))
        return made[-1]

    yield make
    for server in made:
        server.stop()


def _take_frames(src, n: int, timeout_s: float = 20.0) -> list:
    """Up to ``n`` frames from a camera source within ``timeout_s`` (fewer only when they stopped coming)."""
    got: list = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        f = src.next_frame(0.2)
        if f is not None:
            got.append(f)
    return got


@pytest.fixture
def take_frames():
    """``take_frames(src, n, timeout_s=20.0)``: see :func:`_take_frames`."""
    return _take_frames


class RclpyLikeSink:
    """The old ``camera_node._on_event``: every severity through ONE rclpy call site (the real rclpy
    logger, which needs no ``rclpy.init``). It raises ``ValueError: Logger severity cannot be changed
    between calls`` the second time a severity changes; the events it was given are kept."""

    def __init__(self) -> None:
        import rclpy.logging

        self._log = rclpy.logging.get_logger("test_faults_camera")
        self.items: list[tuple[str, str]] = []
        self.raised = 0
        self._lock = threading.Lock()

    def __call__(self, level: str, message: str) -> None:
        with self._lock:
            self.items.append((level, message))
        if level == "debug":
            return
        try:
            {"info": self._log.info, "warning": self._log.warning, "error": self._log.error}[level](message)
        except ValueError:
            self.raised += 1
            raise

    def at(self, level: str) -> list[str]:
        with self._lock:
            return [m for lv, m in self.items if lv == level]


@pytest.fixture
def rclpy_like_sink():
    """``rclpy_like_sink()``: a new :class:`RclpyLikeSink`."""
    return RclpyLikeSink
