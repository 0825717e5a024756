"""parse_image_cdr against rclpy's own serializer: every field of many random Images, and bad bytes refused."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image

from rpa_camera.errors import ImageCodecError
from rpa_camera.image_codec import ENCODINGS, image_to_array, parse_image_cdr, to_msg


def _random_image(rng: np.random.Generator) -> Image:
    """An Image with random fields: any supported (or unknown) encoding, frame_id of 0..9 characters
    (every alignment of what follows), odd sizes, padded rows, either is_bigendian."""
    enc = str(rng.choice([*ENCODINGS, "yuv422", "x" * int(rng.integers(0, 6))]))
    h, w = int(rng.integers(1, 9)), int(rng.integers(1, 13))
    m = Image()
    m.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    m.header.stamp.nanosec = int(rng.integers(0, 10**9))
    m.header.frame_id = "".join(rng.choice(list("abcé_/9"), int(rng.integers(0, 10))))
    m.height, m.width, m.encoding = h, w, enc
    m.is_bigendian = int(rng.integers(0, 2))
    m.step = int(rng.integers(1, 40))
    m.data = rng.integers(0, 256, size=h * m.step, dtype=np.uint8).tobytes()
    return m


def test_every_field_matches_rclpy_on_random_images() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        msg = _random_image(rng)
        wire = serialize_message(msg)
        ref = deserialize_message(wire, Image)  # the independent reference: rclpy's own CDR reader
        v = parse_image_cdr(wire)
        assert (v.stamp_sec, v.stamp_nanosec, v.frame_id) == (ref.header.stamp.sec, ref.header.stamp.nanosec,
                                                                ref.header.frame_id)
        assert (v.height, v.width, v.encoding, v.is_bigendian, v.step) == (ref.height, ref.width, ref.encoding,
                                                                             ref.is_bigendian, ref.step)
        assert bytes(v.data) == bytes(ref.data)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_pixels_decode_as_from_the_message_and_are_not_copied(encoding: str) -> None:
    rng = np.random.default_rng(3)
    dtype = ENCODINGS[encoding].dtype
    shape = (5, 7, ENCODINGS[encoding].channels) if ENCODINGS[encoding].channels > 1 else (5, 7)
    a = rng.integers(0, np.iinfo(dtype).max + 1, size=shape, dtype=dtype)
    wire = serialize_message(to_msg(a, encoding, frame_id="cam"))
    out = image_to_array(parse_image_cdr(wire))
    np.testing.assert_array_equal(out, image_to_array(deserialize_message(wire, Image)))
    np.testing.assert_array_equal(out, a)
    assert np.shares_memory(out, np.frombuffer(wire, np.uint8))  # a view into the serialized bytes


def test_a_720p_frame_is_a_view_of_the_bytes() -> None:
    a = np.random.default_rng(1).integers(0, 256, size=(720, 1280, 3), dtype=np.uint8)
    wire = serialize_message(to_msg(a, "bgr8", frame_id="camera_optical_frame"))
    v = parse_image_cdr(wire)
    assert v.data.readonly and len(v.data) == a.size
    np.testing.assert_array_equal(image_to_array(v), a)


def test_every_truncation_is_refused() -> None:
    msg = to_msg(np.arange(12, dtype=np.uint8).reshape(3, 4), "mono8", frame_id="abc")
    wire = serialize_message(msg)
    for n in range(len(wire)):
        with pytest.raises(ImageCodecError):
            parse_image_cdr(wire[:n])
    assert parse_image_cdr(wire).height == 3


def test_bad_bytes_are_refused_with_a_reason() -> None:
    wire = bytearray(serialize_message(to_msg(np.zeros((2, 2), np.uint8), "mono8", frame_id="abc")))
    with pytest.raises(ImageCodecError, match="encapsulation"):
        parse_image_cdr(b"\x00\x00" + bytes(wire[2:]))  # big-endian CDR: not what our hosts write
    bad = bytearray(wire)
    bad[19] = ord("x")  # frame_id "abc\0" (its length at bytes 12..15, after 4 + 8 of stamp): NUL overwritten
    with pytest.raises(ImageCodecError, match="NUL"):
        parse_image_cdr(bytes(bad))
    bad = bytearray(wire)
    bad[12:16] = (10**6).to_bytes(4, "little")  # frame_id length past the end
    with pytest.raises(ImageCodecError, match="truncated"):
        parse_image_cdr(bytes(bad))
    with pytest.raises(ImageCodecError, match="byte buffer"):
        parse_image_cdr(12345)
