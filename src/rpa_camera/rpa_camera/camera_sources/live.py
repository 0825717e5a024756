"""Live sources: a V4L2 device and a network stream (RTSP / HTTP MJPEG).

A reader thread reads as fast as the source delivers and keeps only the newest
frame, stamped the moment its read returned, so a slow consumer never builds a
queue of stale frames and never blocks on the network. A frame that is replaced
before anyone took it counts as a drop. When the source is lost (a read fails or
times out) the thread closes it and re-opens it with exponential back-off
(``reconnect_initial_s``, doubling up to ``reconnect_max_s``); a successful re-open
counts as a reconnect.
"""

from __future__ import annotations

import glob
import os
import re
import stat
import threading
import time

import cv2
import numpy as np
from rpa_common.workers import Worker

from rpa_camera.camera_sources.base import CameraSource, EventSink, Frame, OutputFormat, Pacer
from rpa_camera.camera_sources.mjpeg import open_mjpeg
from rpa_camera.errors import CameraSourceError

STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt")


class Backoff:
    """Exponential back-off delays: initial, 2x, 4x, ... capped at ``maximum``."""

    def __init__(self, initial_s: float = 0.5, maximum_s: float = 10.0) -> None:
        if initial_s <= 0 or maximum_s < initial_s:
            raise CameraSourceError(f"reconnect back-off needs 0 < initial ({initial_s:g} s) <= max ({maximum_s:g} s)")
        self.initial = initial_s
        self.maximum = maximum_s
        self._next = initial_s

    def next_delay(self) -> float:
        d = self._next
        self._next = min(self._next * 2.0, self.maximum)
        return d

    def reset(self) -> None:
        self._next = self.initial


class LiveSource(CameraSource):
    """Base of device and stream sources: the reader thread, the newest-frame slot and
    reconnects. ``fps`` > 0 caps the rate frames are handed out (the rest are drops);
    0 hands out every new frame."""

    def __init__(self, fps: float = 0.0, output: OutputFormat | None = None, on_event: EventSink | None = None,
                 reconnect_initial_s: float = 0.5, reconnect_max_s: float = 10.0) -> None:
        super().__init__(output, on_event)
        self.fps = float(fps)
        self._pacer = Pacer(self.fps)
        self._backoff = Backoff(reconnect_initial_s, reconnect_max_s)
        self._cond = threading.Condition(self._lock)
        self._latest: tuple[np.ndarray, int] | None = None
        self._latest_seq = 0
        self._taken_seq = 0
        self._thread: Worker | None = None
        self._cap: cv2.VideoCapture | None = None
        self._ever_connected = False
        self._runs = 0

    # subclasses: open the capture (raise CameraSourceError) -----------------------------
    def _connect(self) -> cv2.VideoCapture:
        raise NotImplementedError

    def open(self) -> LiveSource:
        """Open once in the caller's thread (so an error reaches the caller), then start the
        reader thread. With ``require_first`` False a failed first open is retried in the
        background instead."""
        return self._start(require_first=True)

    def _start(self, require_first: bool) -> LiveSource:
        if self._thread is not None:
            return self
        try:
            self._cap = self._connect()
            self._set_connected(True)
        except CameraSourceError as exc:
            if require_first:
                raise
            self._error(f"{exc}; retrying with back-off")
        self._thread = self._supervise(f"{self.kind}-reader", self._run, self._stop)
        return self

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.stop(5.0)
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._set_connected(False)

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        self._set_connected(False)
        if cap is not None:
            try:
                cap.release()
            except Exception as exc:  # a broken capture must not stop the re-open
                self._error(f"{self.description}: releasing the capture failed: {type(exc).__name__}: {exc}")

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        """The newest frame not handed out yet, waiting up to ``timeout_s`` for one."""
        if self._thread is None:
            self.open()
        self._check_failed()
        self._pacer.wait(self._stop)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest_seq == self._taken_seq and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._latest is None or self._latest_seq == self._taken_seq:
                return None
            image, stamp = self._latest
            self._taken_seq = self._latest_seq
            self._latest = None
        return self._emit(image, stamp)

    # ---- the reader thread -----------------------------------------------------------------
    def _run(self, stop: threading.Event) -> None:
        """Read until ``stop``; run under :meth:`_supervise`, which restarts it after an exception
        (then the capture, in an unknown state, is re-opened)."""
        self._runs += 1
        if self._runs > 1 and self._cap is not None:
            self._release()
        was_connected = self._ever_connected or self._cap is not None
        while not stop.is_set():
            if self._cap is None:
                try:
                    self._cap = self._connect()
                except CameraSourceError as exc:
                    delay = self._backoff.next_delay()
                    with self._lock:
                        self.stats.reconnect_attempts += 1
                    self._error(f"{exc}; retrying in {delay:.2g} s")
                    self._stop.wait(delay)
                    continue
                with self._lock:
                    self.stats.connected = True
                    if was_connected:
                        self.stats.reconnects += 1
                    n = self.stats.reconnects
                if was_connected:
                    self.on_event("info", f"{self.description}: reconnected (reconnect {n})")
                was_connected = self._ever_connected = True
            ok, image = self._cap.read()
            stamp = time.time_ns()
            if self._stop.is_set():
                break
            if not ok or image is None or image.size == 0:
                why = getattr(self._cap, "last_error", "") or "read failed"  # MjpegCapture says which limit
                self._release()
                delay = self._backoff.next_delay()
                with self._lock:
                    self.stats.read_failures += 1
                    self.stats.connected = False
                self._error(f"{self.description}: lost ({why}); reopening in {delay:.2g} s")
                self._stop.wait(delay)
                continue
            self._backoff.reset()
            with self._cond:
                self.stats.captured += 1
                if self._latest is not None:
                    self.stats.drops += 1
                self._latest = (image, stamp)
                self._latest_seq += 1
                self._cond.notify_all()


def parse_device(source: str | int) -> str | None:
    """``/dev/videoN`` for a device source (an int, a digit string or a /dev path), else None."""
    if isinstance(source, int) and not isinstance(source, bool):
        return f"/dev/video{source}"
    s = str(source).strip()
    if re.fullmatch(r"\d+", s):
        return f"/dev/video{int(s)}"
    if s.startswith("/dev/"):
        return s
    return None


class DeviceSource(LiveSource):
    """A V4L2 camera. The requested size and rate are asked of the driver; the frames are
    resized afterwards anyway if the driver chose another size."""

    kind = "device"

    def __init__(self, device: str | int, fps: float = 0.0, output: OutputFormat | None = None,
                 on_event: EventSink | None = None, reconnect_initial_s: float = 0.5,
                 reconnect_max_s: float = 10.0) -> None:
        path = parse_device(device)
        if path is None:
            raise CameraSourceError(f"not a camera device: {device!r} (want an index or /dev/videoN)")
        self.path = path
        super().__init__(fps, output, on_event, reconnect_initial_s, reconnect_max_s)
        self._check_exists()

    @property
    def description(self) -> str:
        return f"camera device {self.path}"

    def _check_exists(self) -> None:
        # Checked here rather than left to OpenCV, which prints several backend warnings
        # and then only says it failed.
        try:
            mode = os.stat(self.path).st_mode
        except FileNotFoundError:
            have = sorted(glob.glob("/dev/video*"))
            listing = f"available: {', '.join(have)}" if have else "this machine has no /dev/video* devices"
            raise CameraSourceError(f"camera device {self.path} does not exist ({listing})") from None
        except PermissionError:
            raise CameraSourceError(f"no permission to access {self.path} (is the user in group 'video'?)") from None
        if not stat.S_ISCHR(mode):
            raise CameraSourceError(f"{self.path} is not a camera device (not a character device)")

    def _connect(self) -> cv2.VideoCapture:
        self._check_exists()
        if not os.access(self.path, os.R_OK | os.W_OK):
            raise CameraSourceError(f"no permission to open {self.path} (is the user in group 'video'?)")
        cap = cv2.VideoCapture(self.path, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise CameraSourceError(f"cannot open {self.path} as a V4L2 capture device (busy, or not a camera?)")
        if self.output.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.output.width)
        if self.output.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.output.height)
        if self.fps > 0:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return cap


def is_stream_url(source: str) -> bool:
    m = re.match(r"^([a-zA-Z][a-zA-Z0-9+.-]*)://", str(source))
    return bool(m) and m.group(1).lower() in STREAM_SCHEMES


class StreamSource(LiveSource):
    """A network stream through OpenCV's FFmpeg backend: ``rtsp://``, ``http(s)://`` MJPEG
    (as Wi-Fi drones like the Sky Viper serve), ``udp://`` ... Opening and reading time out
    after ``timeout_s``, so a stream that stalls counts as lost and is re-opened."""

    kind = "stream"

    def __init__(self, url: str, fps: float = 0.0, output: OutputFormat | None = None,
                 on_event: EventSink | None = None, reconnect_initial_s: float = 0.5,
                 reconnect_max_s: float = 10.0, timeout_s: float = 5.0) -> None:
        if not is_stream_url(url):
            raise CameraSourceError(f"not a stream URL: {url!r} (schemes: {', '.join(STREAM_SCHEMES)})")
        self.url = url
        self.timeout_s = float(timeout_s)
        super().__init__(fps, output, on_event, reconnect_initial_s, reconnect_max_s)

    @property
    def description(self) -> str:
        return f"stream {_redact(self.url)}"

    def open(self) -> StreamSource:
        """Start reading; a stream that is not up yet is retried in the background (a drone's
        Wi-Fi camera often comes up after the ground station)."""
        self._start(require_first=False)
        return self

    def _connect(self) -> cv2.VideoCapture:
        if self.url.lower().startswith(("http://", "https://")):
            mjpeg = open_mjpeg(self.url, self.timeout_s, self.description)  # frames with a size limit
            if mjpeg is not None:
                return mjpeg  # type: ignore[return-value]
        ms = int(self.timeout_s * 1000)
        cap = cv2.VideoCapture(self.url, cv2.CAP_FFMPEG,
                               [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])
        if not cap.isOpened():
            cap.release()
            raise CameraSourceError(f"{self.description}: cannot open (unreachable or not a video stream)")
        return cap


def _redact(url: str) -> str:
    """The URL without a password (rtsp://user:pw@host -> rtsp://user:***@host)."""
    return re.sub(r"(://[^:/@]+):[^@/]*@", r"\1:***@", url)
