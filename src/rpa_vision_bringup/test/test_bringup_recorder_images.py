"""The recorder records camera_node's JPEG topic, and keeps every topic's offered QoS as rosbag2 Jazzy does:
in the MCAP channel (read back with the mcap library) and in metadata.yaml (a list of profiles, read back
with rosbags, which decodes the recorded JPEGs)."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rpa_common.testing import node_process, ros_context, wait_for, watch_diagnostics

from rpa_vision_bringup.recorder_node import DEFAULT_TOPICS, recording_topics

pytestmark = pytest.mark.ros

W, H = 96, 64



def test_recorder_records_compressed_images_with_offered_qos(tmp_path: Path) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    folder = tmp_path / "frames"
    folder.mkdir()
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    sources = []
    for i in range(3):
        img = np.stack([xx * 255 / W, yy * 255 / H, np.full_like(xx, 80.0 * i)], axis=-1).astype(np.uint8)
        cv2.imwrite(str(folder / f"f{i}.png"), img)
        sources.append(img)
    bag = tmp_path / "flight"
    topics = ["camera/image_raw/compressed", "camera/camera_info", "/extra"]
    with ros_context("rec_jpeg_test") as node:
        diag = watch_diagnostics(node, "recorder: recorder")
        # a topic of no known type: subscribed when discovered; its publisher offers best effort, depth 7
        extra = node.create_publisher(String, "/extra", QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT))
        rec_params = {"output": str(bag), "topics": topics, "discovery_period_s": 0.1, "flush_period_s": 0.2}
        with node_process("rpa_vision_bringup", "recorder", params=rec_params) as rec, \
                node_process("rpa_camera", "camera_node", params={"source": str(folder), "fps": 20.0}) as cam:
            want = {"/camera/image_raw/compressed", "/camera/camera_info", "/extra"}
            assert wait_for(lambda: recording_topics(diag) >= want and extra.get_subscription_count() > 0, 40.0), \
                (diag, rec.output_lines, cam.output_lines)
            for i in range(5):
                extra.publish(String(data=f"m{i}"))
            assert wait_for(lambda: int(diag.get("messages", "0")) >= 30, 30.0), diag
        assert rec.returncode == 0, rec.output_lines

    # metadata.yaml: rosbag2 Jazzy's (version 9) list of profiles, policy names in lower case
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert set(qos) == want
    for name in ("/camera/image_raw/compressed", "/camera/camera_info"):
        (p,) = qos[name]
        # history and depth are not in DDS discovery data: rmw reports unknown, 0 (rosbag2 writes the same)
        assert (p["reliability"], p["durability"], p["liveliness"], p["history"], p["depth"]) == \
            ("reliable", "volatile", "automatic", "unknown", 0), p
        assert p["deadline"] == {"sec": 9223372036, "nsec": 854775807}  # infinite, as rmw reports it
    (p,) = qos["/extra"]
    assert p["reliability"] == "best_effort"

    # the MCAP channels hold the same profiles (the YAML string ros2 bag play reads), per the mcap library
    from mcap.reader import make_reader

    with open(next(bag.glob("*.mcap")), "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    in_channel = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"]) for c in channels}
    assert in_channel == qos

    # rosbags reads the bag: the QoS parsed, the JPEGs decoded back to the camera's frames
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosReliability

    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/camera/image_raw/compressed"].ext.offered_qos_profiles[0].reliability == \
            QosReliability.RELIABLE
        jpegs = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(connections=[conns["/camera/image_raw/compressed"]])]
    assert len(jpegs) >= 10
    for m in jpegs:
        assert m.format == "bgr8; jpeg compressed bgr8"
        img = cv2.imdecode(np.frombuffer(bytes(m.data), np.uint8), cv2.IMREAD_COLOR)
        assert max(cv2.PSNR(img, s) for s in sources) > 33.0


def test_pi_bringup_records_the_compressed_images() -> None:
    """The Pi bring-up records the JPEG topic, and everything the recorder records by default."""
    from rpa_common.package_url import resolve_package_url

    cfg = yaml.safe_load(Path(resolve_package_url("package://rpa_vision_bringup/config/pi_vps.yaml")).read_text())
    (rec,) = [p for p in cfg["processes"] if p["name"] == "recorder"]
    assert "camera/image_raw/compressed" in rec["params"]["topics"]
    assert set(DEFAULT_TOPICS) <= set(rec["params"]["topics"])
