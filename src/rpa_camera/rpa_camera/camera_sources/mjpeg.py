"""An HTTP MJPEG (``multipart/x-mixed-replace``) reader whose frames have a size limit.

OpenCV's FFmpeg backend buffers a multipart part until its boundary comes: a server that
sends one endless "frame" grew camera_node to 1.3 GB in each 5 s read timeout (issue 22).
:class:`MjpegCapture` reads the stream itself, with the same small interface as
``cv2.VideoCapture`` (``isOpened``, ``read``, ``release``), and refuses:

- a part whose ``Content-Length`` is over ``max_frame_bytes`` (before reading it);
- a part without one that grows past ``max_frame_bytes`` before its boundary;
- a JPEG whose header claims more than ``max_pixels`` (a small file that decodes into gigabytes);
- a frame that takes longer than ``timeout_s`` to arrive (a server that trickles bytes).

Each refusal is a failed ``read`` with the reason in ``last_error``; the stream source then
re-opens with back-off, as for any lost stream. Memory stays within about one frame's limit.
Only ``multipart/x-mixed-replace`` is read here; :func:`open_mjpeg` answers None for anything
else (an HTTP-served video file, HLS), which stays with FFmpeg.
"""

from __future__ import annotations

import base64
import contextlib
import http.client
import time
import urllib.parse

import cv2
import numpy as np

from rpa_camera.errors import CameraSourceError

MAX_FRAME_BYTES = 16 << 20  # a 4K JPEG at quality 100 is well under this
MAX_PIXELS = 8192 * 8192
_CHUNK = 64 << 10
_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


class FrameRefused(Exception):
    """One frame broke a limit; the stream is given up (re-opened by the source)."""


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker, or None when the header holds none."""
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        if marker in _SOF:
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


class MjpegCapture:
    """``multipart/x-mixed-replace`` JPEG frames from an open HTTP response, each within the limits."""

    def __init__(self, conn: http.client.HTTPConnection, resp: http.client.HTTPResponse, boundary: bytes,
                 timeout_s: float, max_frame_bytes: int = MAX_FRAME_BYTES, max_pixels: int = MAX_PIXELS) -> None:
        self._conn, self._resp = conn, resp
        self._marker = b"--" + boundary
        self.timeout_s = timeout_s
        self.max_frame_bytes = max_frame_bytes
        self.max_pixels = max_pixels
        self._buf = bytearray()
        self.last_error = ""
        self.frames = 0

    def isOpened(self) -> bool:  # cv2.VideoCapture's name
        return self._resp is not None

    def release(self) -> None:
        resp, self._resp = self._resp, None
        if resp is not None:
            with contextlib.suppress(Exception):
                resp.close()
        with contextlib.suppress(Exception):
            self._conn.close()

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self._resp is None:
            return False, None
        try:
            jpg = self._next_part(time.monotonic() + self.timeout_s)
            w_h = jpeg_size(jpg)
            if w_h is not None and w_h[0] * w_h[1] > self.max_pixels:
                raise FrameRefused(f"a JPEG of {w_h[0]}x{w_h[1]} pixels, over the {self.max_pixels} pixel limit")
            image = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                raise FrameRefused(f"a part of {len(jpg)} bytes that is not a JPEG")
        except (FrameRefused, OSError, http.client.HTTPException) as exc:
            self.last_error = str(exc) or type(exc).__name__
            self.release()
            return False, None
        self.frames += 1
        return True, image

    # ---- multipart parsing ---------------------------------------------------------------------
    def _fill(self, deadline: float) -> None:
        if time.monotonic() > deadline:
            raise FrameRefused(f"no whole frame within {self.timeout_s:g} s")
        chunk = self._resp.read1(_CHUNK)  # type: ignore[union-attr]
        if not chunk:
            raise FrameRefused("the stream ended")
        self._buf += chunk

    def _next_part(self, deadline: float) -> bytes:
        limit = self.max_frame_bytes
        while True:  # the boundary line, then the part's headers
            start = self._buf.find(self._marker)
            end = self._buf.find(b"\r\n\r\n", start) if start >= 0 else -1
            if end >= 0:
                break
            if len(self._buf) > limit:
                raise FrameRefused(f"no part boundary within {limit >> 20} MiB")
            self._fill(deadline)
        headers = bytes(self._buf[start:end]).decode("latin-1").split("\r\n")[1:]
        del self._buf[:end + 4]
        length = next((h.split(":", 1)[1].strip() for h in headers if h.lower().startswith("content-length:")), "")
        if length.isdigit():
            n = int(length)
            if n > limit:
                raise FrameRefused(f"a frame of {n} bytes announced, over the {limit >> 20} MiB limit")
            while len(self._buf) < n:
                self._fill(deadline)
            part = bytes(self._buf[:n])
            del self._buf[:n]
            return part
        scanned = 0
        while True:  # no length: up to the next boundary (each byte scanned once, not once per chunk)
            nxt = self._buf.find(self._marker, scanned)
            scanned = max(0, len(self._buf) - len(self._marker) + 1)
            if nxt >= 0:
                part = bytes(self._buf[:nxt]).rstrip(b"\r\n")
                del self._buf[:nxt]
                return part
            if len(self._buf) > limit:
                raise FrameRefused(f"a frame over the {limit >> 20} MiB limit (no boundary after {len(self._buf)} "
                                   "bytes)")
            self._fill(deadline)


def open_mjpeg(url: str, timeout_s: float, description: str, max_frame_bytes: int = MAX_FRAME_BYTES,
               max_pixels: int = MAX_PIXELS) -> MjpegCapture | None:
    """A capture on an http(s) URL that serves ``multipart/x-mixed-replace``; None when it serves something
    else (FFmpeg reads that). CameraSourceError when it cannot be reached or answers with an error status."""
    u = urllib.parse.urlsplit(url)
    cls = http.client.HTTPSConnection if u.scheme == "https" else http.client.HTTPConnection
    conn = cls(u.hostname or "", u.port, timeout=timeout_s)
    headers = {"Accept": "multipart/x-mixed-replace, */*"}
    if u.username is not None:
        cred = f"{urllib.parse.unquote(u.username)}:{urllib.parse.unquote(u.password or '')}"
        headers["Authorization"] = "Basic " + base64.b64encode(cred.encode()).decode()
    path = (u.path or "/") + (f"?{u.query}" if u.query else "")
    try:
        conn.request("GET", path, headers=headers)
        resp = conn.getresponse()
    except (OSError, http.client.HTTPException) as exc:  # TimeoutError is an OSError
        conn.close()
        raise CameraSourceError(f"{description}: cannot open ({exc or type(exc).__name__})") from None
    ctype = resp.getheader("Content-Type", "")
    if resp.status != 200 or not ctype.lower().startswith("multipart/x-mixed-replace"):
        conn.close()
        if resp.status != 200:
            raise CameraSourceError(f"{description}: cannot open (HTTP {resp.status} {resp.reason})")
        return None
    boundary = next((p.split("=", 1)[1].strip().strip('"') for p in ctype.split(";")[1:]
                     if p.strip().lower().startswith("boundary=")), "")
    if not boundary:
        conn.close()
        raise CameraSourceError(f"{description}: multipart stream without a boundary")
    return MjpegCapture(conn, resp, boundary.removeprefix("--").encode("latin-1"), timeout_s, max_frame_bytes,
                        max_pixels)
