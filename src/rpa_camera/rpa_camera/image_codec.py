"""sensor_msgs/Image <-> numpy, the suite's one image codec (cv_bridge is not on PyPI).

Supported encodings: mono8, mono16, bgr8, rgb8, bgra8, rgba8. Decoding honours row
padding (``step`` larger than ``width * channels * itemsize``) and ``is_bigendian``
for 16-bit data; it returns a view into the message buffer where it can (no copy
when rows are unpadded and the byte order is native). Encoding writes unpadded rows
in native (little-endian on every platform we run on) byte order.

Works with any object that has the Image fields (``height``, ``width``, ``encoding``,
``is_bigendian``, ``step``, ``data``), so the core needs no ROS import; :func:`to_msg`
imports ``sensor_msgs`` lazily.

:func:`parse_image_cdr` reads those fields straight from a serialized ``sensor_msgs/Image``
(the CDR bytes a ``raw=True`` subscription delivers), ``data`` as a view into those bytes: the
receiver skips building a Python message (one fewer 2.7 MB copy per 720p bgr8 frame).
"""

from __future__ import annotations

import array as _array
import struct
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from rpa_camera.errors import ImageCodecError


@dataclass(frozen=True)
class Encoding:
    name: str
    channels: int
    dtype: np.dtype


ENCODINGS: dict[str, Encoding] = {
    e.name: e
    for e in (
        Encoding("mono8", 1, np.dtype(np.uint8)),
        Encoding("mono16", 1, np.dtype(np.uint16)),
        Encoding("bgr8", 3, np.dtype(np.uint8)),
        Encoding("rgb8", 3, np.dtype(np.uint8)),
        Encoding("bgra8", 4, np.dtype(np.uint8)),
        Encoding("rgba8", 4, np.dtype(np.uint8)),
    )
}

_NATIVE_BIG = sys.byteorder == "big"


def encoding_info(encoding: str) -> Encoding:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ImageCodecError(
            f"unsupported image encoding '{encoding}' (supported: {', '.join(ENCODINGS)})") from None


def image_to_array(msg: Any) -> np.ndarray:
    """Decode an Image message into an (H, W) or (H, W, C) array.

    Raises :class:`ImageCodecError` for an unknown encoding, a zero or negative size,
    a ``step`` shorter than one row, or ``data`` whose length is not ``height * step``.
    """
    enc = encoding_info(msg.encoding)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageCodecError(f"image has no pixels ({w}x{h})")
    row_bytes = w * enc.channels * enc.dtype.itemsize
    if step < row_bytes:
        raise ImageCodecError(
            f"step {step} is shorter than one row of {w} {enc.name} pixels ({row_bytes} bytes)")
    if step % enc.dtype.itemsize:
        raise ImageCodecError(f"step {step} is not a multiple of the {enc.dtype.itemsize}-byte sample size")
    try:
        flat = _as_bytes(msg.data)
    except (TypeError, ValueError) as exc:
        raise ImageCodecError(f"image data is not a byte buffer ({type(msg.data).__name__}: {exc})") from None
    n = flat.size
    if n != h * step:
        raise ImageCodecError(f"image data is {n} bytes; height {h} x step {step} needs {h * step}")
    dtype = enc.dtype
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder(">" if msg.is_bigendian else "<")
    rows = flat.reshape(h, step)[:, :row_bytes]
    arr = rows.view(dtype).reshape((h, w, enc.channels) if enc.channels > 1 else (h, w))
    if dtype.itemsize > 1 and dtype.byteorder not in ("=", "|") and (dtype.byteorder == ">") != _NATIVE_BIG:
        arr = arr.astype(enc.dtype)  # to native byte order
    return arr


def _as_bytes(data: Any) -> np.ndarray:
    """A flat uint8 view of ``data`` (array.array('B'), bytes, bytearray, memoryview, ndarray, list)."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8) if data.flags.c_contiguous else np.ascontiguousarray(data).view(
            np.uint8).reshape(-1)
    if isinstance(data, (list, tuple)):
        return np.asarray(data, dtype=np.uint8).reshape(-1)
    return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)


@dataclass(frozen=True)
class ImageView:
    """The fields of a serialized ``sensor_msgs/Image`` (:func:`parse_image_cdr`); ``data`` is a
    read-only view into the serialized bytes (valid as long as they are)."""

    stamp_sec: int
    stamp_nanosec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


_CDR_LE = b"\x00\x01"  # the encapsulation id of plain little-endian CDR (what Fast DDS writes on our hosts)
_U32, _I32 = struct.Struct("<I"), struct.Struct("<i")


def parse_image_cdr(buf: Any) -> ImageView:
    """The fields of a ``sensor_msgs/Image`` serialized as ROS 2 does (the 4-byte encapsulation header,
    then plain little-endian CDR: header.stamp sec int32 / nanosec uint32, frame_id string, height, width uint32,
    encoding string, is_bigendian uint8, step uint32, data uint8[]; each primitive aligned to its size
    from the end of the encapsulation header; a string is a uint32 length counting its NUL, then the
    bytes). No pixel is copied. Raises :class:`ImageCodecError` for bytes that are not such a message
    (unknown encapsulation, truncated, a length running past the end, a string without its NUL)."""
    try:
        mv = memoryview(buf).cast("B")
    except TypeError as exc:
        raise ImageCodecError(f"serialized image is not a byte buffer ({type(buf).__name__}: {exc})") from None
    end = len(mv)
    if end < 4:
        raise ImageCodecError(f"serialized image is {end} bytes: no CDR encapsulation header")
    if bytes(mv[:2]) != _CDR_LE:
        raise ImageCodecError(f"serialized image has encapsulation {bytes(mv[:2]).hex()}: not little-endian "
                              "plain CDR (0001)")
    pos = 4  # alignment counts from here

    def take(n: int, what: str) -> int:
        nonlocal pos
        start = pos
        if n < 0 or start + n > end:
            raise ImageCodecError(f"serialized image is truncated: {what} needs {n} bytes at offset {start - 4}, "
                                  f"{end - start} left")
        pos = start + n
        return start

    def uint(what: str, fmt: struct.Struct = _U32) -> int:
        nonlocal pos
        pos += -(pos - 4) % 4
        return fmt.unpack_from(mv, take(4, what))[0]

    def string(what: str) -> str:
        n = uint(f"the length of {what}")
        start = take(n, what)
        if n == 0:
            return ""
        if mv[start + n - 1] != 0:
            raise ImageCodecError(f"serialized image: {what} ({n} bytes) does not end with NUL")
        try:
            return bytes(mv[start:start + n - 1]).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ImageCodecError(f"serialized image: {what} is not UTF-8 ({exc})") from None

    sec = uint("header.stamp.sec", _I32)
    nanosec = uint("header.stamp.nanosec")
    frame_id = string("header.frame_id")
    height, width = uint("height"), uint("width")
    encoding = string("encoding")
    is_bigendian = mv[take(1, "is_bigendian")]
    step = uint("step")
    n = uint("the length of data")
    start = take(n, "data")
    return ImageView(sec, nanosec, frame_id, height, width, encoding, is_bigendian, step,
                     mv[start:start + n].toreadonly())


def _image_array(array: np.ndarray, encoding: str) -> np.ndarray:
    """``array`` checked against ``encoding``: C-contiguous, native byte order, (H, W[, C])."""
    enc = encoding_info(encoding)
    a = np.asarray(array)
    if a.dtype.kind == enc.dtype.kind and a.dtype.itemsize == enc.dtype.itemsize and a.dtype != enc.dtype:
        a = a.astype(enc.dtype)  # the same samples in the other byte order: make them native
    if a.dtype != enc.dtype:
        raise ImageCodecError(f"{encoding} needs dtype {enc.dtype}, got {a.dtype}")
    want_ndim = 2 if enc.channels == 1 else 3
    if enc.channels == 1 and a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != want_ndim or (enc.channels > 1 and a.shape[2] != enc.channels):
        raise ImageCodecError(f"{encoding} needs shape (H, W{'' if enc.channels == 1 else f', {enc.channels}'})"
                              f", got {a.shape}")
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise ImageCodecError(f"image has no pixels ({w}x{h})")
    return np.ascontiguousarray(a)


def array_to_image_fields(array: np.ndarray, encoding: str) -> dict[str, Any]:
    """The Image fields (height, width, encoding, is_bigendian, step, data) for ``array``."""
    a = _image_array(array, encoding)
    enc = ENCODINGS[encoding]
    return {
        "height": int(a.shape[0]),
        "width": int(a.shape[1]),
        "encoding": encoding,
        "is_bigendian": int(_NATIVE_BIG and enc.dtype.itemsize > 1),
        "step": int(a.shape[1]) * enc.channels * enc.dtype.itemsize,
        "data": a.tobytes(),
    }


def to_msg(array: np.ndarray, encoding: str, stamp: Any = None, frame_id: str = "") -> Any:
    """Build a ``sensor_msgs/Image`` from ``array``."""
    from sensor_msgs.msg import Image

    a = _image_array(array, encoding)
    enc = ENCODINGS[encoding]
    msg = Image()
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = int(_NATIVE_BIG and enc.dtype.itemsize > 1)
    msg.step = int(a.shape[1]) * enc.channels * enc.dtype.itemsize
    # One copy, straight into the array.array the message keeps (assigning bytes would
    # copy twice and, with ROS_PYTHON_CHECK_FIELDS=1, check every byte in Python).
    data = _array.array("B")
    data.frombytes(memoryview(a).cast("B"))
    msg.data = data
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def to_bgr(array: np.ndarray, encoding: str) -> np.ndarray:
    """Convert a decoded image to 8-bit BGR (for OpenCV processing)."""
    import cv2

    enc = encoding_info(encoding)
    if enc.name == "bgr8":
        return array
    if enc.name == "rgb8":
        return cv2.cvtColor(array, cv2.COLOR_RGB2BGR)
    if enc.name == "bgra8":
        return cv2.cvtColor(array, cv2.COLOR_BGRA2BGR)
    if enc.name == "rgba8":
        return cv2.cvtColor(array, cv2.COLOR_RGBA2BGR)
    if enc.name == "mono8":
        return cv2.cvtColor(array, cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor((array >> 8).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def to_gray(array: np.ndarray, encoding: str) -> np.ndarray:
    """Convert a decoded image to 8-bit grayscale (what the detectors consume)."""
    import cv2

    enc = encoding_info(encoding)
    if enc.name == "mono8":
        return array
    if enc.name == "mono16":
        return (array >> 8).astype(np.uint8)
    code = {"bgr8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_RGB2GRAY,
            "bgra8": cv2.COLOR_BGRA2GRAY, "rgba8": cv2.COLOR_RGBA2GRAY}[enc.name]
    return cv2.cvtColor(array, code)


def convert(array: np.ndarray, src_encoding: str, dst_encoding: str) -> np.ndarray:
    """Convert between the supported 8-bit colour/mono encodings (mono16 -> 8-bit by >> 8)."""
    import cv2

    if src_encoding == dst_encoding:
        return array
    encoding_info(dst_encoding)
    if dst_encoding == "mono8":
        return to_gray(array, src_encoding)
    bgr = to_bgr(array, src_encoding)
    if dst_encoding == "bgr8":
        return bgr
    if dst_encoding == "rgb8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if dst_encoding == "bgra8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    if dst_encoding == "rgba8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA)
    if dst_encoding == "mono16":
        return to_gray(bgr, "bgr8").astype(np.uint16) * 257
    raise ImageCodecError(f"cannot convert {src_encoding} to {dst_encoding}")


def jpeg_format(encoding: str) -> str:
    """``CompressedImage.format`` for a JPEG of an ``encoding`` image, as image_transport's
    ``compressed`` plugin writes it: ``"<raw encoding>; jpeg compressed <bgr8|mono8>"`` (colour
    is compressed as bgr8, grey as mono8; a subscriber reads the raw encoding from the first field)."""
    return f"{encoding}; jpeg compressed {'mono8' if encoding_info(encoding).channels == 1 else 'bgr8'}"


def encode_jpeg(array: np.ndarray, encoding: str, quality: int) -> bytes:
    """JPEG bytes of a decoded image (colour as BGR, grey as 8-bit), ``quality`` 1..100."""
    import cv2

    if not 1 <= int(quality) <= 100:
        raise ImageCodecError(f"JPEG quality {quality} is outside 1..100")
    img = to_gray(array, encoding) if encoding_info(encoding).channels == 1 else to_bgr(array, encoding)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ImageCodecError(f"JPEG encoding of a {img.shape} {encoding} image failed")
    return buf.tobytes()


def to_compressed_msg(array: np.ndarray, encoding: str, quality: int, header: Any = None) -> Any:
    """Build a ``sensor_msgs/CompressedImage`` (JPEG, image_transport's ``format``) from ``array``."""
    from sensor_msgs.msg import CompressedImage

    msg = CompressedImage()
    if header is not None:
        msg.header = header
    msg.format = jpeg_format(encoding)
    data = _array.array("B")
    data.frombytes(encode_jpeg(array, encoding, quality))
    msg.data = data
    return msg
