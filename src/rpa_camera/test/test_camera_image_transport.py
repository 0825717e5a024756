"""camera_node's images as other ROS tools take them: REP-2003 QoS (a default-QoS subscriber, as RViz
uses, receives them) and camera/image_raw/compressed (JPEG, decoded by a real peer, encoded only while
someone subscribes)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rpa_common.qos import SENSOR_QOS
from rpa_common.stamps import header_stamp_ns
from rpa_common.testing import node_process, ros_context, set_parameters, wait_for, watch_diagnostics
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from rpa_camera.image_codec import image_to_array

pytestmark = pytest.mark.ros

W, H = 160, 120


def _frames(folder: Path, n: int = 4) -> None:
    """Smooth colour gradients with a few hard edges (what a camera sees), distinct per frame."""
    folder.mkdir()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    for i in range(n):
        img = np.stack([xx * 255 / W, yy * 255 / H, np.full_like(xx, 40.0 * i)], axis=-1)
        img[30:60, 40 + 10 * i:90 + 10 * i] = (20, 200, 230)
        cv2.imwrite(str(folder / f"f{i}.png"), img.astype(np.uint8))



def test_default_qos_subscriber_receives_images_and_camera_info(tmp_path: Path) -> None:
    """rclpy's default QoS (reliable, volatile, keep last 10: RViz's and image_proc's) receives
    camera_node's images and camera_info; the offered QoS is reliable, volatile (REP-2003)."""
    _frames(tmp_path / "frames")
    images: list[Image] = []
    infos: list[CameraInfo] = []
    default_qos = QoSProfile(depth=10)
    assert default_qos.reliability == ReliabilityPolicy.RELIABLE
    assert default_qos.durability == DurabilityPolicy.VOLATILE
    with ros_context("camera_default_qos_test") as node:
        node.create_subscription(Image, "camera/image_raw", images.append, default_qos)
        node.create_subscription(CameraInfo, "camera/camera_info", infos.append, default_qos)
        with node_process("rpa_camera", "camera_node", params={"source": str(tmp_path / "frames"), "fps": 20.0}) as p:
            assert wait_for(lambda: len(images) >= 5 and len(infos) >= 5, 40.0), "\n".join(p.output_lines)
            offered = [i.qos_profile for t in ("camera/image_raw", "camera/camera_info", "camera/image_raw/compressed")
                       for i in node.get_publishers_info_by_topic(f"/{t}")]
    assert len(offered) == 3
    assert all(q.reliability == ReliabilityPolicy.RELIABLE and q.durability == DurabilityPolicy.VOLATILE
               for q in offered), offered
    assert (images[-1].width, images[-1].height, images[-1].encoding) == (W, H, "bgr8")


def test_compressed_is_a_jpeg_of_the_raw_frame_with_live_quality(tmp_path: Path) -> None:
    """A sensor-data subscriber to camera/image_raw/compressed gets, per raw frame (same header), a JPEG
    that cv2.imdecode turns back into that frame (PSNR); image_transport's format string; jpeg_quality
    is live (lower quality: smaller and less faithful)."""
    _frames(tmp_path / "frames")
    raw: dict[int, np.ndarray] = {}
    jpeg: list[CompressedImage] = []

    def on_raw(m: Image) -> None:
        raw[header_stamp_ns(m)] = image_to_array(m).copy()

    with ros_context("camera_jpeg_test") as node:
        node.create_subscription(Image, "camera/image_raw", on_raw, SENSOR_QOS)
        node.create_subscription(CompressedImage, "camera/image_raw/compressed", jpeg.append, SENSOR_QOS)
        params = {"source": str(tmp_path / "frames"), "fps": 20.0, "encoding": "rgb8", "jpeg_quality": 95}
        with node_process("rpa_camera", "camera_node", params=params) as p:
            def matched() -> list[tuple[CompressedImage, np.ndarray]]:
                return [(c, raw[s]) for c in list(jpeg) if (s := header_stamp_ns(c)) in raw]

            assert wait_for(lambda: len(matched()) >= 5, 40.0), "\n".join(p.output_lines)
            high = matched()
            (r,) = set_parameters(node, "/camera_node", {"jpeg_quality": 10})
            assert r.successful, r.reason
            n = len(jpeg)
            assert wait_for(lambda: len(jpeg) >= n + 10, 30.0)
            low = matched()[-5:]
            (r,) = set_parameters(node, "/camera_node", {"jpeg_quality": 0})
            assert not r.successful and "jpeg_quality" in r.reason
    for c, _ in high + low:
        assert c.format == "rgb8; jpeg compressed bgr8"  # as image_transport's compressed plugin writes it
        assert c.header.frame_id == "camera_optical_frame"

    def decoded(c: CompressedImage) -> np.ndarray:
        bgr = cv2.imdecode(np.frombuffer(bytes(c.data), np.uint8), cv2.IMREAD_COLOR)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # the raw frames are rgb8

    psnr_high = [cv2.PSNR(decoded(c), a) for c, a in high]
    psnr_low = [cv2.PSNR(decoded(c), a) for c, a in low]
    assert min(psnr_high) > 33.0, psnr_high  # q95: 35 dB (4:2:0 chroma on the hard colour edges)
    assert max(psnr_low) < min(psnr_high) - 5.0, (psnr_low, psnr_high)
    assert max(len(c.data) for c, _ in low) < min(len(c.data) for c, _ in high)


def test_no_jpeg_encoding_without_subscribers(tmp_path: Path) -> None:
    """Frames flow with no subscriber to the compressed topic: not one JPEG is encoded (the ``jpeg frames``
    counter stays 0); a subscriber turns encoding on, and leaving turns it off again."""
    _frames(tmp_path / "frames")
    got: list[CompressedImage] = []
    with ros_context("camera_jpeg_idle_test") as node:
        diag = watch_diagnostics(node, "camera_node: camera")
        with node_process("rpa_camera", "camera_node", params={"source": str(tmp_path / "frames"), "fps": 30.0}) as p:
            assert wait_for(lambda: int(diag.get("frames", 0)) >= 40, 40.0), "\n".join(p.output_lines)
            assert diag["jpeg frames"] == "0", diag
            sub = node.create_subscription(CompressedImage, "camera/image_raw/compressed", got.append, SENSOR_QOS)
            assert wait_for(lambda: len(got) >= 5 and int(diag["jpeg frames"]) >= 5, 30.0), diag
            node.destroy_subscription(sub)
            pubs = node.get_publishers_info_by_topic("/camera/image_raw/compressed")
            assert len(pubs) == 1
            # the camera sees the subscriber gone: its count stops (diagnostics come once a second)
            frames_then = int(diag["frames"])
            assert wait_for(lambda: int(diag["frames"]) >= frames_then + 30, 30.0)
            stopped = int(diag["jpeg frames"])
            assert wait_for(lambda: int(diag["frames"]) >= frames_then + 90, 40.0)
            assert int(diag["jpeg frames"]) == stopped, diag
