"""Issue 13 item 7: ``bag://PATH`` plays a recorded bag's images back with their original stamps, the
recorded camera_info as the camera model and the recorded ground truth beside each frame. The bag is
written here with rosbags' own writer (MCAP), independently of the suite's recorder."""

import time

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from rpa_camera.camera_sources import EndOfStream, SourceConfig, open_source, source_kind
from rpa_camera.errors import CameraSourceError

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
T0_NS = 1_765_000_000_123_456_789


def _header(ns):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id="camera_optical_frame")


def _image(ns, arr, encoding):
    h, w = arr.shape[:2]
    return T["sensor_msgs/msg/Image"](header=_header(ns), height=h, width=w, encoding=encoding, is_bigendian=0,
                                      step=arr.strides[0], data=arr.reshape(-1).view(np.uint8).copy())


def _info(ns, w, h):
    k = np.array([400.0, 0, w / 2, 0, 410.0, h / 2, 0, 0, 1])
    p = np.array([400.0, 0, w / 2, 0, 0, 410.0, h / 2, 0, 0, 0, 1, 0])
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return T["sensor_msgs/msg/CameraInfo"](header=_header(ns), height=h, width=w, distortion_model="plumb_bob",
                                           d=np.array([-0.1, 0.01, 0, 0, 0]), k=k, r=np.eye(3).reshape(-1), p=p,
                                           binning_x=0, binning_y=0, roi=roi)


def _pose(ns, xyz):
    m = T
    pose = m["geometry_msgs/msg/Pose"](position=m["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                       orientation=m["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    return m["geometry_msgs/msg/PoseStamped"](header=_header(ns), pose=pose)


def _write_bag(path, n=8, period_ns=50_000_000, encoding="rgb8", w=32, h=24, topic="/camera/image_raw",
               extra_image_topic=None, storage=StoragePlugin.MCAP):
    rng = np.random.default_rng(0)
    frames = []
    with Writer(path, version=9, storage_plugin=storage) as wr:
        ci = wr.add_connection(topic, "sensor_msgs/msg/Image", typestore=STORE)
        cc = wr.add_connection(topic.rsplit("/", 1)[0] + "/camera_info", "sensor_msgs/msg/CameraInfo", typestore=STORE)
        cg = wr.add_connection(topic.rsplit("/", 1)[0] + "/ground_truth/target_pose", "geometry_msgs/msg/PoseStamped",
                               typestore=STORE)
        cx = wr.add_connection(extra_image_topic, "sensor_msgs/msg/Image", typestore=STORE) if extra_image_topic \
            else None
        for i in range(n):
            ns = T0_NS + i * period_ns
            arr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            frames.append((ns, arr))
            t = ns + 3_000_000  # received 3 ms later
            wr.write(ci, t, STORE.serialize_cdr(_image(ns, arr, encoding), "sensor_msgs/msg/Image"))
            wr.write(cc, t, STORE.serialize_cdr(_info(ns, w, h), "sensor_msgs/msg/CameraInfo"))
            wr.write(cg, t, STORE.serialize_cdr(_pose(ns, (0.01 * i, 0.0, 1.5)), "geometry_msgs/msg/PoseStamped"))
            if cx is not None:
                wr.write(cx, t, STORE.serialize_cdr(_image(ns, arr, encoding), "sensor_msgs/msg/Image"))
    return frames


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_bag_plays_back_with_its_stamps_pixels_camera_info_and_ground_truth(tmp_path, storage):
    frames = _write_bag(tmp_path / "bag", storage=storage)
    assert source_kind(f"bag://{tmp_path / 'bag'}") == "bag"
    got = []
    with open_source(SourceConfig(f"bag://{tmp_path / 'bag'}", fps=0.0, encoding="bgr8")) as src:
        model = src.camera_model()
        assert (model.fx, model.fy, model.width, model.height) == (400.0, 410.0, 32, 24)
        assert model.D[0] == pytest.approx(-0.1)
        assert src.timing == "sim_time" and src.recorded_fps == pytest.approx(20.0)
        t0 = time.monotonic()
        with pytest.raises(EndOfStream):
            while True:
                got.append(src.next_frame())
        elapsed = time.monotonic() - t0
        stats = src.snapshot()
    assert [f.stamp_ns for f in got] == [ns for ns, _ in frames]  # original stamps, to the ns
    for f, (_, rgb) in zip(got, frames, strict=True):
        np.testing.assert_array_equal(f.image, rgb[:, :, ::-1])  # rgb8 recorded, bgr8 asked for
    assert [f.ground_truth.T_target_in_cam.t[0] for f in got] == pytest.approx([0.01 * i for i in range(8)])
    assert elapsed >= 0.9 * 7 * 0.05  # paced by the recorded stamps (7 gaps of 50 ms)
    assert (stats.frames, stats.header_frames, stats.read_failures) == (8, 8, 0)
    assert stats.connected and not src.snapshot().connected  # open inside the with, closed after it
    with pytest.raises(EndOfStream, match="closed"):
        src.next_frame()


def test_fps_plays_at_that_rate_and_topic_picks_one_of_several(tmp_path):
    _write_bag(tmp_path / "bag", n=4, period_ns=10**9, topic="/uav1/camera/image_color",
               extra_image_topic="/uav1/camera/image_rect")
    with pytest.raises(CameraSourceError, match="several image topics"):
        open_source(SourceConfig(f"bag://{tmp_path / 'bag'}", fps=0.0))
    with open_source(SourceConfig(f"bag://{tmp_path / 'bag'}?topic=/uav1/camera/image_rect", fps=50.0)) as src:
        assert src.topic == "/uav1/camera/image_rect" and src.camera_model().fx == 400.0  # the sibling info
        t0 = time.monotonic()
        stamps = [src.next_frame().stamp_ns for _ in range(4)]
        elapsed = time.monotonic() - t0
    assert stamps == [T0_NS + i * 10**9 for i in range(4)]
    assert elapsed < 2.0  # 50 fps, not the recorded 1 s apart


def test_bad_bags_are_one_readable_error(tmp_path):
    with pytest.raises(CameraSourceError, match="bag not found"):
        open_source(SourceConfig(f"bag://{tmp_path / 'missing'}"))
    _write_bag(tmp_path / "bag", n=2)
    with pytest.raises(CameraSourceError, match=r"no sensor_msgs/msg/Image topic /nope \(its image topics: "):
        open_source(SourceConfig(f"bag://{tmp_path / 'bag'}?topic=/nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraSourceError, match="cannot read bag"):
        open_source(SourceConfig(f"bag://{tmp_path / 'empty'}"))
    with pytest.raises(CameraSourceError, match="give the bag folder"):
        open_source(SourceConfig("bag://"))


def test_an_undecodable_frame_is_skipped_and_counted(tmp_path):
    arr = np.zeros((4, 6, 3), np.uint8)
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        c = wr.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=STORE)
        for i in range(3):
            msg = _image(T0_NS + i, arr, "bgr8")
            if i == 1:
                msg.data = msg.data[:-5]  # truncated: not height * step bytes
            wr.write(c, T0_NS + i, STORE.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    events = []
    with open_source(SourceConfig(f"bag://{tmp_path / 'bag'}", fps=100.0),
                     on_event=lambda level, m: events.append((level, m))) as src:
        stamps = [src.next_frame().stamp_ns for _ in range(2)]
        with pytest.raises(EndOfStream):
            src.next_frame()
        stats = src.snapshot()
    assert stamps == [T0_NS, T0_NS + 2]
    assert stats.read_failures == 1 and "frame 1" in stats.last_error and "not decodable" in stats.last_error
    assert any(level == "warning" and "skipped" in m for level, m in events)


def test_camera_node_on_a_bag_logs_its_real_size_and_rate(tmp_path):
    """camera_node with width/height/fps 0 on a bag: the start line says what it publishes (it said
    'nativexnative, 0 fps')."""
    from rpa_common.testing import node_process, wait_for

    _write_bag(tmp_path / "bag", n=40, w=32, h=24)  # 20 fps recorded
    params = {"source": f"bag://{tmp_path / 'bag'}", "fps": 0.0, "width": 0, "height": 0, "encoding": "bgr8"}
    with node_process("rpa_camera", "camera_node", params=params) as proc:
        assert wait_for(lambda: any("camera_node: bag" in ln for ln in proc.output_lines), 30.0), proc.output_lines
    line = next(ln for ln in proc.output_lines if "camera_node: bag" in ln)
    assert "(32x24, 20 fps (the source's), bgr8)" in line, line
    assert "native" not in line and " 0 fps" not in line
    half = dict(params, width=16)  # one side given: the other keeps the aspect ratio
    with node_process("rpa_camera", "camera_node", params=half) as proc:
        assert wait_for(lambda: any("camera_node: bag" in ln for ln in proc.output_lines), 30.0), proc.output_lines
    assert "(16x12, 20 fps" in next(ln for ln in proc.output_lines if "camera_node: bag" in ln)


def test_a_bag_of_compressed_images_plays_back_decoded_with_its_siblings(tmp_path):
    """What ``./rpa sim --bag`` records: camera/image_raw/compressed (no raw images) beside camera_info and the
    ground truth. PNG frames (lossless) must come back pixel for pixel; a JPEG one within its quality; an
    undecodable one is skipped and counted."""
    import cv2

    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(3)]
    smooth = np.dstack([np.tile(np.linspace(0, 255, 32, dtype=np.uint8), (24, 1))] * 3)  # JPEG-friendly

    def compressed(ns, fmt, data):
        return T["sensor_msgs/msg/CompressedImage"](header=_header(ns), format=fmt,
                                                    data=np.frombuffer(data, np.uint8).copy())

    payloads = [("bgr8; png compressed bgr8", cv2.imencode(".png", f)[1].tobytes()) for f in frames]
    payloads.append(("bgr8; jpeg compressed bgr8", cv2.imencode(".jpg", smooth, [cv2.IMWRITE_JPEG_QUALITY, 95])[1]
                     .tobytes()))
    payloads.insert(1, ("bgr8; jpeg compressed bgr8", b"\xff\xd8 not a jpeg"))
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        cj = wr.add_connection("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=STORE)
        cc = wr.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=STORE)
        cg = wr.add_connection("/camera/ground_truth/target_pose", "geometry_msgs/msg/PoseStamped", typestore=STORE)
        for i, (fmt, data) in enumerate(payloads):
            ns = T0_NS + i * 10_000_000
            wr.write(cj, ns, STORE.serialize_cdr(compressed(ns, fmt, data), "sensor_msgs/msg/CompressedImage"))
            wr.write(cc, ns, STORE.serialize_cdr(_info(ns, 32, 24), "sensor_msgs/msg/CameraInfo"))
            wr.write(cg, ns, STORE.serialize_cdr(_pose(ns, (0.1 * i, 0.0, 1.0)), "geometry_msgs/msg/PoseStamped"))
    events = []
    with open_source(SourceConfig(f"bag://{tmp_path / 'bag'}", fps=0.0, encoding="bgr8"),
                     on_event=lambda level, msg: events.append((level, msg))) as src:
        assert src.topic == "/camera/image_raw/compressed" and src.camera_model().fx == 400.0
        got = [src.next_frame() for _ in range(4)]
        with pytest.raises(EndOfStream):
            src.next_frame()
        stats = src.snapshot()
    for f, want in zip(got[:3], frames, strict=True):
        np.testing.assert_array_equal(f.image, want)
    assert np.abs(got[3].image.astype(int) - smooth).max() <= 8  # JPEG q95 of a smooth ramp
    assert [f.stamp_ns for f in got] == [T0_NS + i * 10_000_000 for i in (0, 2, 3, 4)]
    assert [f.ground_truth.T_target_in_cam.t[0] for f in got] == pytest.approx([0.0, 0.2, 0.3, 0.4])
    assert stats.read_failures == 1 and any("not decodable" in m for _, m in events)
    with open_source(SourceConfig(f"bag://{tmp_path / 'bag'}", fps=0.0, encoding="mono8")) as src:
        assert src.next_frame().image.shape == (24, 32)  # decoded BGR, converted as asked
