"""What every camera source shares: the frame, the statistics, the output format.

No ROS here. A source hands out :class:`Frame` objects from
:meth:`CameraSource.next_frame`; each holds the image already resized and converted
to the requested encoding, and its capture time in nanoseconds of the system clock
(``time.time_ns()``, which is ROS time when ``use_sim_time`` is off), or of the
simulation clock for the simulated camera in ``sim_time`` mode.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from rpa_common.workers import Worker

from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CameraSourceError, ImageCodecError
from rpa_camera.image_codec import ENCODINGS, convert

EventSink = Callable[[str, str], None]
"""``sink(level, message)`` with level one of ``debug``, ``info``, ``warning``, ``error``."""

_log = logging.getLogger("rpa_camera.camera_sources")


def log_event(level: str, message: str) -> None:
    """The default event sink: Python logging."""
    _log.log(getattr(logging, level.upper(), logging.INFO), message)


class _SafeSink:
    """An event sink that never raises: a failing sink must not take a reader or render
    thread down (rclpy's logger raises when one call site logs at two severities). A
    failure is counted, and the event goes to Python logging instead."""

    def __init__(self, sink: EventSink) -> None:
        self.sink = sink
        self.failures = 0

    def __call__(self, level: str, message: str) -> None:
        try:
            self.sink(level, message)
        except Exception as exc:
            self.failures += 1
            with contextlib.suppress(Exception):
                log_event(level, f"{message} (event sink failed: {type(exc).__name__}: {exc})")


class EndOfStream(CameraSourceError):
    """A video file or image folder ended and ``loop`` is off. The message says how much was read."""


@dataclass
class Frame:
    image: np.ndarray
    """(H, W) or (H, W, C) in :attr:`encoding`, at the requested size."""
    encoding: str
    stamp_ns: int
    """Capture time, ns since the epoch (system clock, or the sim clock in ``sim_time`` mode)."""
    seq: int
    """0, 1, 2, ... in the order frames were handed out."""
    index: int = -1
    """Position in the file / folder / simulation (frame number within the current pass)."""
    name: str = ""
    """The image file name for a folder source."""
    ground_truth: Any = None
    """Simulated camera only: the renderer's exact ground truth for this frame."""


@dataclass
class SourceStats:
    """Counters a node copies into its diagnostics. Updated under the source's lock."""

    frames: int = 0
    """Frames handed out by :meth:`CameraSource.next_frame`."""
    captured: int = 0
    """Frames read from the device / file / stream / folder / renderer."""
    drops: int = 0
    """Frames captured (or, for the sim, time slots passed) that were never handed out."""
    late: int = 0
    """Frames handed out later than one frame period after they were due."""
    read_failures: int = 0
    """Failed reads (decode errors, a stream that stopped delivering)."""
    reconnects: int = 0
    """Successful re-opens of a live source after it was lost."""
    reconnect_attempts: int = 0
    """Re-open attempts that failed (each followed by a longer back-off)."""
    loops: int = 0
    """Completed passes over a file or folder that were restarted."""
    connected: bool = False
    header_frames: int = 0
    """Frame count that a video file's header announces (0 if unknown)."""
    frames_read_in_pass: int = 0
    """Frames decoded in the current (or last) pass over a file or folder."""
    last_error: str = ""
    thread_errors: int = 0
    """Exceptions that escaped a source's worker thread (each one reported, the thread restarted)."""
    failed: str = ""
    """Why the source's worker thread gave up (then :meth:`CameraSource.next_frame` raises)."""
    extra: dict[str, float] = field(default_factory=dict)
    """Source-specific values (the sim's render time, real-time factor, ...)."""

    def copy(self) -> SourceStats:
        s = SourceStats(**{k: v for k, v in self.__dict__.items() if k != "extra"})
        s.extra = dict(self.extra)
        return s


@dataclass
class OutputFormat:
    """Size and encoding every frame is turned into. 0 for width/height keeps the native size;
    one of them 0 keeps the aspect ratio."""

    width: int = 0
    height: int = 0
    encoding: str = "bgr8"

    def __post_init__(self) -> None:
        if self.encoding not in ENCODINGS:
            raise CameraSourceError(f"unsupported output encoding '{self.encoding}' "
                                    f"(supported: {', '.join(ENCODINGS)})")
        if self.width < 0 or self.height < 0:
            raise CameraSourceError(f"output size must not be negative, got {self.width}x{self.height}")

    def target_size(self, w: int, h: int) -> tuple[int, int]:
        if self.width and self.height:
            return self.width, self.height
        if self.width:
            return self.width, max(1, round(h * self.width / w))
        if self.height:
            return max(1, round(w * self.height / h)), self.height
        return w, h

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Resize and convert an OpenCV image (BGR, BGRA, gray 8/16 bit) to this format."""
        image, native = native_encoding(image)
        h, w = image.shape[:2]
        tw, th = self.target_size(w, h)
        if (tw, th) != (w, h):
            interp = cv2.INTER_AREA if tw * th < w * h else cv2.INTER_LINEAR
            image = cv2.resize(image, (tw, th), interpolation=interp)
        return convert(image, native, self.encoding)


def native_encoding(image: np.ndarray) -> tuple[np.ndarray, str]:
    """The image (16-bit colour reduced to 8 bits) and its encoding, as OpenCV hands it out."""
    if image is None or image.size == 0:
        raise ImageCodecError("empty image")
    if image.dtype == np.uint16 and image.ndim == 3:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        image = image.reshape(image.shape[:2])
        if image.dtype == np.uint8:
            return image, "mono8"
        if image.dtype == np.uint16:
            return image, "mono16"
    elif image.dtype == np.uint8 and image.shape[2] == 3:
        return image, "bgr8"
    elif image.dtype == np.uint8 and image.shape[2] == 4:
        return image, "bgra8"
    raise ImageCodecError(f"cannot use a {image.dtype} image of shape {image.shape} as a camera frame")


class CameraSource:
    """Base of all sources. Use as a context manager, or call :meth:`open` / :meth:`close`.

    :meth:`next_frame` blocks for at most ``timeout_s`` and returns the next frame, or
    None when none came in time (a live source that is down or between frames). It
    raises :class:`EndOfStream` when a file or folder is done and ``loop`` is off.
    """

    kind = "source"
    MAX_THREAD_RESTARTS = 20
    """Restarts of a worker thread (reader, renderer) before the source counts as failed."""

    def __init__(self, output: OutputFormat | None = None, on_event: EventSink | None = None) -> None:
        self.output = output or OutputFormat()
        self.on_event: EventSink = _SafeSink(on_event or log_event)
        self.stats = SourceStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        """Set by :meth:`close`: the source's threads and waits end, :meth:`next_frame` raises."""
        self._seq = 0
        self.native_size: tuple[int, int] | None = None
        """(width, height) of the frames before resizing, once known."""

    # ---- interface -----------------------------------------------------------------
    @property
    def description(self) -> str:
        return self.kind

    def open(self) -> CameraSource:
        return self

    def close(self) -> None:
        """Stop the source (set the stop event) and mark it disconnected; a subclass that holds
        more (a reader, a thread, a capture) calls this, then releases what it holds."""
        self._stop.set()
        self._set_connected(False)

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        raise NotImplementedError

    def set_live(self, name: str, value: object) -> None:
        """Apply a live parameter the source declared (``Param(..., live=True)`` in its ``PARAMETERS``,
        ``name`` without the source's prefix); a source that declares none never gets a call."""
        raise CameraSourceError(f"{type(self).__name__} has no live parameter '{name}'")

    def camera_model(self) -> CameraModel | None:
        """The exact camera model, where the source knows it (the simulated camera)."""
        return None

    def snapshot(self) -> SourceStats:
        with self._lock:
            return self.stats.copy()

    # ---- helpers for subclasses ------------------------------------------------------
    def __enter__(self) -> CameraSource:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _emit(self, image: np.ndarray, stamp_ns: int, index: int = -1, name: str = "",
              ground_truth: Any = None) -> Frame:
        if self.native_size is None:
            self.native_size = (int(image.shape[1]), int(image.shape[0]))
        out = self.output.apply(image)
        frame = Frame(out, self.output.encoding, int(stamp_ns), self._seq, index, name, ground_truth)
        self._seq += 1
        with self._lock:
            self.stats.frames += 1
        return frame

    def _set_connected(self, connected: bool) -> None:
        with self._lock:
            self.stats.connected = connected

    def _error(self, message: str, level: str = "warning") -> None:
        with self._lock:
            self.stats.last_error = message
        self.on_event(level, message)

    def _supervise(self, name: str, target: Callable[[threading.Event], None], stop: threading.Event,
                   max_restarts: int | None = None) -> Worker:
        """Run ``target(stop)`` as a supervised thread: an exception is reported once (an
        error event and ``thread_errors``) and the target restarted with back-off; past
        ``max_restarts`` the source is marked failed and :meth:`next_frame` raises."""

        def on_error(exc: BaseException, restarts: int) -> None:
            with self._lock:
                self.stats.thread_errors += 1
            self._error(f"{self.description}: {name} thread failed ({type(exc).__name__}: {exc}); "
                        f"restart {restarts + 1}", "error")

        def on_give_up(exc: BaseException) -> None:
            with self._lock:
                self.stats.failed = f"{name} thread gave up after {exc.__class__.__name__}: {exc}"

        return Worker(name, target, on_error=on_error, on_give_up=on_give_up, backoff_s=0.1, max_backoff_s=2.0,
                      max_restarts=self.MAX_THREAD_RESTARTS if max_restarts is None else max_restarts,
                      stop=stop).start()

    def _check_failed(self) -> None:
        with self._lock:
            failed = self.stats.failed
        if failed:
            raise CameraSourceError(f"{self.description}: {failed}")


class Pacer:
    """Hands out due times ``t0 + k / fps`` on the monotonic clock; restarts the schedule
    instead of bursting when the consumer fell behind."""

    def __init__(self, fps: float) -> None:
        self.period = 1.0 / fps if fps > 0 else 0.0
        self._next: float | None = None

    def wait(self, stop: threading.Event | None = None) -> bool:
        """Sleep until the next slot. Returns True when the slot was missed by more than a period."""
        now = time.monotonic()
        if self._next is None or self.period == 0.0:
            self._next = now + self.period
            return False
        late = now - self._next > self.period
        if late:
            self._next = now
        delay = self._next - now
        if delay > 0:
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
        self._next += self.period
        return late
