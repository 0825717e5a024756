"""Sources that we pace ourselves: a video file and a folder of images.

Both decode the next frame first and then wait for its slot (``1 / fps`` apart), so a
frame leaves on time whenever decoding is faster than the frame rate. The capture
time is the moment the frame is handed out, as for a camera that filmed it then.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import cv2
import numpy as np

from rpa_camera.camera_sources.base import (
    CameraSource,
    EndOfStream,
    EventSink,
    Frame,
    OutputFormat,
    Pacer,
    native_encoding,
)
from rpa_camera.errors import CameraSourceError, ImageCodecError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".pnm", ".webp")
MAX_FPS = 1000.0


class PacedSource(CameraSource):
    """Reads frames in passes (a pass = the file or the folder once), at ``fps``."""

    def __init__(self, fps: float, loop: bool = True, output: OutputFormat | None = None,
                 on_event: EventSink | None = None) -> None:
        super().__init__(output, on_event)
        if not 0 < fps <= MAX_FPS:
            raise CameraSourceError(f"fps must be in (0, {MAX_FPS:g}], got {fps:g}")
        self.fps = float(fps)
        self.loop = loop
        self._pacer = Pacer(self.fps)
        self._opened = False
        self._passes = 0

    # subclasses: start a pass, read the next image of the pass (None at its end),
    # and describe how the pass ended
    def _start_pass(self) -> None:
        raise NotImplementedError

    def _read(self) -> tuple[np.ndarray, int, str] | None:
        raise NotImplementedError

    def _end_message(self, n: int) -> tuple[str, str]:
        """(level, message) for the end of a pass that gave ``n`` frames."""
        raise NotImplementedError

    def open(self) -> PacedSource:
        if not self._opened:
            self._start_pass()
            self._opened = True
            self._set_connected(True)
        return self

    def next_frame(self, timeout_s: float = 1.0) -> Frame | None:
        """The next frame at its slot (blocks for at most one frame period; :meth:`close`
        interrupts). Raises :class:`EndOfStream` at the end without ``loop``."""
        if not self._opened:
            self.open()
        if self._stop.is_set():
            raise EndOfStream(f"{self.description}: closed")
        got = self._read()
        if got is None:
            got = self._next_pass()
        image, index, name = got
        with self._lock:
            self.stats.captured += 1
            self.stats.frames_read_in_pass += 1
        late = self._pacer.wait(self._stop)
        if late:
            with self._lock:
                self.stats.late += 1
        return self._emit(image, time.time_ns(), index, name)

    def _next_pass(self) -> tuple[np.ndarray, int, str]:
        n = self.stats.frames_read_in_pass
        level, message = self._end_message(n)
        self._passes += 1
        if n == 0:
            try:  # a retry (the node restarts its capture loop) starts a fresh pass
                with self._lock:
                    self.stats.frames_read_in_pass = 0
                self._start_pass()
            except CameraSourceError:
                pass
            raise CameraSourceError(f"{message}; no frame could be read")
        if not self.loop:
            self.on_event(level, message + "; loop is off, stopping")
            raise EndOfStream(message)
        # Say it in full once; later passes of the same file end the same way.
        self.on_event(level if self._passes == 1 else "debug", message + "; looping")
        with self._lock:
            self.stats.loops += 1
            self.stats.frames_read_in_pass = 0
        self._start_pass()
        got = self._read()
        if got is None:
            raise CameraSourceError(f"{self.description}: no frame could be read after restarting it")
        return got


class VideoFileSource(PacedSource):
    """A video file through OpenCV (FFmpeg). ``fps`` 0 plays it at its header's rate.

    OpenCV can decode fewer frames than a file's header announces (OpenCV 5.1 decodes
    68 of the 444 frames of ``tree.avi``). A failed read before the announced end is
    retried a few times, then taken as the end of the pass and reported with both
    counts; it never hangs.
    """

    kind = "file"
    READ_RETRIES = 3

    def __init__(self, path: str | Path, fps: float = 0.0, loop: bool = True, output: OutputFormat | None = None,
                 on_event: EventSink | None = None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise CameraSourceError(f"video file not found: {self.path}")
        if not self.path.is_file():
            raise CameraSourceError(f"not a video file: {self.path}")
        self._cap: cv2.VideoCapture | None = None
        cap = self._open_capture()
        header_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.header_fps = header_fps if 0 < header_fps <= MAX_FPS else 0.0
        self.header_frames = max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0))
        cap.release()
        super().__init__(fps if fps > 0 else (self.header_fps or 30.0), loop, output, on_event)
        self.stats.header_frames = self.header_frames
        self._index = 0

    @property
    def description(self) -> str:
        return f"video file {self.path.name}"

    def _open_capture(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise CameraSourceError(f"cannot open video file {self.path}: OpenCV {cv2.__version__} "
                                    f"({cv2.videoio_registry.getBackendName(cv2.CAP_FFMPEG)}) has no decoder for it")
        return cap

    def _start_pass(self) -> None:
        if self._cap is not None:
            self._cap.release()
        self._cap = self._open_capture()  # reopening is more robust than seeking to 0
        self._index = 0

    def _read(self) -> tuple[np.ndarray, int, str] | None:
        assert self._cap is not None
        tries = self.READ_RETRIES if self._index < self.header_frames else 1
        for _ in range(tries):
            ok, image = self._cap.read()
            if ok and image is not None:
                self._index += 1
                return image, self._index - 1, ""
        return None

    def _end_message(self, n: int) -> tuple[str, str]:
        if self.header_frames and n < self.header_frames:
            with self._lock:
                self.stats.read_failures += 1
            msg = (f"{self.description}: short read: decoded {n} of the {self.header_frames} frames its header "
                   f"announces (OpenCV {cv2.__version__} failed to decode frame {n})")
            if self._passes == 0:
                with self._lock:
                    self.stats.last_error = msg
            return "warning", msg
        return "info", f"{self.description}: end of video after {n} frames"

    def close(self) -> None:
        super().close()
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def natural_key(name: str) -> list[object]:
    """Sort key that puts img2 before img10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


class ImageFolderSource(PacedSource):
    """Every image file in a folder (not its subfolders), in natural sort order, at ``fps``.

    The folder is listed again at the start of every pass, so images added while it
    loops are picked up. An unreadable image (corrupt, truncated, or of a type a camera
    frame cannot be: a float TIFF) is skipped and counted as a read failure every time,
    and reported once per file name.
    """

    kind = "folder"

    def __init__(self, path: str | Path, fps: float = 30.0, loop: bool = True, output: OutputFormat | None = None,
                 on_event: EventSink | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise CameraSourceError(f"image folder not found: {self.path}")
        super().__init__(fps, loop, output, on_event)
        self._files: list[Path] = []
        self._pos = 0
        self._reported: set[str] = set()
        self._list()

    @property
    def description(self) -> str:
        return f"image folder {self.path}"

    def _list(self) -> None:
        files = [p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
        if not files:
            raise CameraSourceError(f"no images in folder {self.path} (looked for {', '.join(IMAGE_EXTENSIONS)})")
        self._files = sorted(files, key=lambda p: natural_key(p.name))

    def _start_pass(self) -> None:
        self._list()
        self._pos = 0
        with self._lock:
            self.stats.header_frames = len(self._files)

    def _read(self) -> tuple[np.ndarray, int, str] | None:
        while self._pos < len(self._files):
            p = self._files[self._pos]
            self._pos += 1
            why = ""
            try:
                image = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                if image is None or not image.size:
                    why = "not decodable (corrupt, truncated or not an image)"
                else:
                    native_encoding(image)  # one a camera frame can be, or ImageCodecError
            except (cv2.error, ImageCodecError, OSError) as exc:
                why = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            if not why:
                return image, self._pos - 1, p.name
            with self._lock:
                self.stats.read_failures += 1
            message = f"{self.description}: cannot read image {p.name} ({why}), skipped"
            if p.name in self._reported:
                with self._lock:
                    self.stats.last_error = message
                self.on_event("debug", message)
            else:
                self._reported.add(p.name)
                self._error(message)
        return None

    def _end_message(self, n: int) -> tuple[str, str]:
        skipped = len(self._files) - n
        names = [p.name for p in self._files if p.name in self._reported]
        listed = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
        extra = f" ({skipped} unreadable skipped: {listed})" if skipped and names else (
            f" ({skipped} unreadable skipped)" if skipped else "")
        return "info", f"{self.description}: showed all {n} images{extra}"
