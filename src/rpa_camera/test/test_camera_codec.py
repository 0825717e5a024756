"""The image codec against real sensor_msgs/Image messages (CDR round trips) and hand-built buffers."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rpa_common.errors import UserError
from sensor_msgs.msg import Image

from rpa_camera.errors import ImageCodecError
from rpa_camera.image_codec import ENCODINGS, array_to_image_fields, convert, image_to_array, to_msg

SHAPES = {"mono8": (), "mono16": (), "bgr8": (3,), "rgb8": (3,), "bgra8": (4,), "rgba8": (4,)}


def _random(encoding: str, h: int = 7, w: int = 11, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dtype = ENCODINGS[encoding].dtype
    return rng.integers(0, np.iinfo(dtype).max + 1, size=(h, w, *SHAPES[encoding]), dtype=dtype)


def _msg(height: int, width: int, encoding: str, step: int, data: bytes, bigendian: int = 0) -> Image:
    m = Image()
    m.height, m.width, m.encoding, m.step, m.is_bigendian = height, width, encoding, step, bigendian
    m.data = data
    return m


def test_every_supported_encoding_is_covered() -> None:
    assert set(ENCODINGS) == set(SHAPES)


@pytest.mark.parametrize("encoding", sorted(SHAPES))
def test_round_trip_through_a_serialized_image(encoding: str) -> None:
    a = _random(encoding)
    msg = to_msg(a, encoding, frame_id="cam_optical_frame")
    wire = serialize_message(msg)
    back = deserialize_message(wire, Image)
    itemsize = ENCODINGS[encoding].dtype.itemsize
    channels = 1 if not SHAPES[encoding] else SHAPES[encoding][0]
    assert (back.height, back.width, back.encoding) == (7, 11, encoding)
    assert back.step == 11 * channels * itemsize
    assert back.is_bigendian == 0  # this machine is little-endian; we write native order
    assert back.header.frame_id == "cam_optical_frame"
    out = image_to_array(back)
    assert out.dtype == a.dtype and out.shape == a.shape
    np.testing.assert_array_equal(out, a)


def test_layout_is_row_major_interleaved() -> None:
    # Independent of the codec: pixel (row 1, col 2) of a bgr8 image starts at 1*step + 2*3.
    a = np.zeros((2, 3, 3), np.uint8)
    a[1, 2] = (10, 20, 30)
    msg = to_msg(a, "bgr8")
    data = bytes(msg.data)
    assert data[1 * 9 + 2 * 3: 1 * 9 + 2 * 3 + 3] == bytes([10, 20, 30])


def test_stamp_and_frame_id_are_set() -> None:
    from builtin_interfaces.msg import Time

    msg = to_msg(np.zeros((2, 2), np.uint8), "mono8", Time(sec=12, nanosec=345), "f")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 345, "f")


@pytest.mark.parametrize("encoding", sorted(SHAPES))
def test_padded_step_is_honoured(encoding: str) -> None:
    a = _random(encoding, seed=1)
    row = a.reshape(a.shape[0], -1).view(np.uint8).reshape(a.shape[0], -1)  # the row bytes, little-endian
    pad = 13 if ENCODINGS[encoding].dtype.itemsize == 1 else 14
    padded = np.concatenate([row, np.full((row.shape[0], pad), 0xAB, np.uint8)], axis=1)
    msg = _msg(a.shape[0], a.shape[1], encoding, row.shape[1] + pad, padded.tobytes())
    out = image_to_array(deserialize_message(serialize_message(msg), Image))
    np.testing.assert_array_equal(out, a)


def test_big_endian_mono16_decodes_by_value() -> None:
    # Bytes 0x01 0x02 are 258 big-endian and 513 little-endian.
    data = bytes([0x01, 0x02, 0xFF, 0x00, 0x00, 0x01, 0x12, 0x34])
    big = image_to_array(_msg(2, 2, "mono16", 4, data, bigendian=1))
    little = image_to_array(_msg(2, 2, "mono16", 4, data, bigendian=0))
    assert big.tolist() == [[258, 65280], [1, 0x1234]]
    assert little.tolist() == [[513, 255], [256, 0x3412]]
    assert big.dtype == np.uint16 and big.dtype.isnative


def test_big_endian_mono16_with_padding() -> None:
    a = _random("mono16", 5, 6, seed=2)
    rows = a.astype(">u2").view(np.uint8).reshape(5, 12)
    padded = np.concatenate([rows, np.zeros((5, 4), np.uint8)], axis=1)
    out = image_to_array(_msg(5, 6, "mono16", 16, padded.tobytes(), bigendian=1))
    np.testing.assert_array_equal(out, a)


def test_a_big_endian_array_is_encoded_in_native_order() -> None:
    a = _random("mono16", seed=3)
    msg = to_msg(a.astype(">u2"), "mono16")
    assert msg.is_bigendian == 0
    np.testing.assert_array_equal(np.frombuffer(bytes(msg.data), "<u2").reshape(a.shape), a)


def test_decoding_an_unpadded_image_does_not_copy() -> None:
    msg = to_msg(_random("bgr8"), "bgr8")
    out = image_to_array(msg)
    assert np.shares_memory(out, np.frombuffer(msg.data, np.uint8))


def test_fields_helper_matches_message() -> None:
    a = _random("rgba8")
    f = array_to_image_fields(a, "rgba8")
    msg = to_msg(a, "rgba8")
    assert (f["height"], f["width"], f["step"], f["is_bigendian"]) == (msg.height, msg.width, msg.step, 0)
    assert f["data"] == bytes(msg.data)


# ---- malformed messages -----------------------------------------------------------------------
def test_data_shorter_than_height_times_step() -> None:
    with pytest.raises(ImageCodecError, match=r"30 bytes; height 4 x step 9 needs 36"):
        image_to_array(_msg(4, 3, "bgr8", 9, bytes(30)))


def test_data_longer_than_height_times_step() -> None:
    with pytest.raises(ImageCodecError, match="needs 36"):
        image_to_array(_msg(4, 3, "bgr8", 9, bytes(40)))


@pytest.mark.parametrize("encoding", ["yuv422", "32FC1", "bayer_rggb8", "", "BGR8"])
def test_unknown_encoding(encoding: str) -> None:
    with pytest.raises(ImageCodecError, match="unsupported image encoding"):
        image_to_array(_msg(2, 2, encoding, 6, bytes(12)))


def test_step_shorter_than_a_row() -> None:
    with pytest.raises(ImageCodecError, match=r"step 8 is shorter than one row of 3 bgr8 pixels \(9 bytes\)"):
        image_to_array(_msg(2, 3, "bgr8", 8, bytes(16)))


def test_mono16_step_not_a_multiple_of_two() -> None:
    with pytest.raises(ImageCodecError, match="multiple"):
        image_to_array(_msg(2, 2, "mono16", 5, bytes(10)))


def test_empty_image() -> None:
    with pytest.raises(ImageCodecError, match="no pixels"):
        image_to_array(_msg(0, 4, "mono8", 4, b""))


def test_codec_error_is_a_user_error() -> None:
    assert issubclass(ImageCodecError, UserError)


@pytest.mark.parametrize(("array", "encoding", "match"), [
    (np.zeros((2, 2, 3), np.uint16), "bgr8", "dtype"),
    (np.zeros((2, 2), np.uint8), "bgr8", "shape"),
    (np.zeros((2, 2, 4), np.uint8), "rgb8", "shape"),
    (np.zeros((2, 2), np.float32), "mono16", "dtype"),
    (np.zeros((0, 2), np.uint8), "mono8", "no pixels"),
    (np.zeros((2, 2), np.uint8), "hsv8", "unsupported"),
])
def test_bad_arrays_are_refused(array: np.ndarray, encoding: str, match: str) -> None:
    with pytest.raises(ImageCodecError, match=match):
        to_msg(array, encoding)


def test_single_channel_3d_array_is_accepted_as_mono() -> None:
    a = _random("mono8")
    np.testing.assert_array_equal(image_to_array(to_msg(a[:, :, None], "mono8")), a)


# ---- conversions ------------------------------------------------------------------------------------
def test_convert_colour_orders() -> None:
    bgr = _random("bgr8", seed=4)
    np.testing.assert_array_equal(convert(bgr, "bgr8", "rgb8"), bgr[:, :, ::-1])
    bgra = convert(bgr, "bgr8", "bgra8")
    np.testing.assert_array_equal(bgra[:, :, :3], bgr)
    assert (bgra[:, :, 3] == 255).all()
    np.testing.assert_array_equal(convert(bgr, "bgr8", "rgba8")[:, :, :3], bgr[:, :, ::-1])
    np.testing.assert_array_equal(convert(convert(bgr, "bgr8", "rgb8"), "rgb8", "bgr8"), bgr)


def test_convert_to_grey_follows_bt601() -> None:
    bgr = _random("bgr8", seed=5)
    b, g, r = (bgr[:, :, i].astype(float) for i in range(3))
    ref = 0.299 * r + 0.587 * g + 0.114 * b
    assert np.abs(convert(bgr, "bgr8", "mono8").astype(float) - ref).max() <= 1.0
    assert np.abs(convert(bgr[:, :, ::-1].copy(), "rgb8", "mono8").astype(float) - ref).max() <= 1.0


def test_convert_between_bit_depths() -> None:
    m8 = _random("mono8", seed=6)
    m16 = convert(m8, "mono8", "mono16")
    assert m16.dtype == np.uint16
    np.testing.assert_array_equal(m16, m8.astype(np.uint16) * 257)  # 255 -> 65535
    np.testing.assert_array_equal(convert(m16, "mono16", "mono8"), m8)
    np.testing.assert_array_equal(convert(m8, "mono8", "bgr8"), np.repeat(m8[:, :, None], 3, axis=2))


def test_convert_refuses_unknown_encodings() -> None:
    with pytest.raises(ImageCodecError):
        convert(_random("bgr8"), "bgr8", "nv12")
    with pytest.raises(ImageCodecError):
        convert(_random("bgr8"), "yuv", "mono8")
