"""The recorder writes a rosbag2 bag that rosbags (an independent reader) decodes."""

import time

import numpy as np
import pytest
import yaml
from rpa_common.testing import node_process, ros_context, wait_for, watch_diagnostics

from rpa_vision_bringup.recorder_node import recording_topics
from rpa_vision_bringup.recording import BagWriter, RecordingError, read_bag

pytestmark = pytest.mark.ros


def test_recorder_node_records_poses_images_and_our_own_types(tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS

    from rpa_camera.image_codec import image_to_array, to_msg
    from rpa_interfaces.msg import VpsStatus

    bag = tmp_path / "flight"
    img = (np.arange(48 * 64 * 3) % 251).astype(np.uint8).reshape(48, 64, 3)
    with ros_context("rec_src") as node:
        diag = watch_diagnostics(node, "recorder: recorder")
        pose_pub = node.create_publisher(PoseStamped, "vps/target/pose", RELIABLE_QOS)
        st_pub = node.create_publisher(VpsStatus, "vps/status", RELIABLE_QOS)
        img_pub = node.create_publisher(type(to_msg(img, "bgr8")), "camera/image_raw", SENSOR_QOS)
        params = {"output": str(bag), "topics": ["vps/target/pose", "vps/status", "camera/image_raw"],
                  "discovery_period_s": 0.1}
        with node_process("rpa_vision_bringup", "recorder", params=params) as rec:
            # Ready from the graph: the recorder says (in /diagnostics) it records the three topics, and each
            # of our publishers has matched its subscription.
            pubs = (pose_pub, st_pub, img_pub)
            assert wait_for(lambda: recording_topics(diag) >= {"/vps/target/pose", "/vps/status", "/camera/image_raw"}
                            and all(p.get_subscription_count() > 0 for p in pubs), 20), (diag, rec.output_lines)
            for i in range(20):
                p = PoseStamped()
                p.header.frame_id = "camera_optical_frame"
                p.header.stamp.sec = 100 + i
                p.pose.position.z = 1.0 + i
                pose_pub.publish(p)
                s = VpsStatus(detected=True, reset_counter=i % 3, track_state="acquired")
                st_pub.publish(s)
                img_pub.publish(to_msg(img, "bgr8", frame_id="cam"))
                time.sleep(0.03)
            # all 40 reliable messages (and most images) counted as recorded before the recorder is stopped
            assert wait_for(lambda: int(diag.get("messages", "0")) >= 55, 20), diag
        assert rec.returncode == 0, rec.output_lines
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    msgs = list(read_bag(bag))
    poses = [m.msg for m in msgs if m.topic == "/vps/target/pose"]
    assert [p.pose.position.z for p in poses] == [1.0 + i for i in range(20)]
    assert poses[3].header.stamp.sec == 103 and poses[0].header.frame_id == "camera_optical_frame"
    status = [m.msg for m in msgs if m.topic == "/vps/status"]
    assert [s.reset_counter for s in status] == [i % 3 for i in range(20)]
    images = [m.msg for m in msgs if m.topic == "/camera/image_raw"]
    assert len(images) >= 15  # best effort: allow a few losses
    np.testing.assert_array_equal(image_to_array(images[0]), img)


def test_bag_writer_refuses_an_existing_bag_and_a_bad_storage(tmp_path):
    with pytest.raises(RecordingError, match="storage must be"):
        BagWriter(tmp_path / "a", storage="rosbag1")
    (tmp_path / "b").mkdir()
    with pytest.raises(RecordingError, match="already exists"):
        BagWriter(tmp_path / "b")
    with pytest.raises(RecordingError, match="not a rosbag2 bag"):
        list(read_bag(tmp_path / "b"))


def test_sqlite3_storage_round_trip_and_unknown_type(tmp_path):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    w = BagWriter(tmp_path / "s", storage="sqlite3")
    with pytest.raises(RecordingError, match="unknown message type"):
        w.add_topic("/x", "nope_msgs/msg/Nope")
    w.add_topic("/n", "std_msgs/Float64")
    cls = store.types["std_msgs/msg/Float64"]
    for i in range(5):
        w.write("/n", 1000 + i, store.serialize_cdr(cls(data=float(i)), "std_msgs/msg/Float64"))
    w.close()
    got = list(read_bag(tmp_path / "s"))
    assert [m.msg.data for m in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert [m.timestamp_ns for m in got] == [1000, 1001, 1002, 1003, 1004]
