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
    # a topic filter reads only those topics, and one that matches nothing reads nothing (not everything)
    assert {m.topic for m in read_bag(bag, ["/vps/status"])} == {"/vps/status"}
    assert list(read_bag(bag, ["vps/status"])) == []  # relative: bags hold absolute names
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


def _rosidl_rihs01(msgtype: str) -> str:
    """The type's RIHS01 as rosidl generated it at build time (share/<pkg>/msg/<Name>.json)."""
    import json
    from pathlib import Path

    from ament_index_python.packages import get_package_share_directory

    pkg, _, name = msgtype.split("/")
    doc = json.loads((Path(get_package_share_directory(pkg)) / "msg" / f"{name}.json").read_text())
    return next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == msgtype)


TYPES = {"/n": "std_msgs/msg/Float64", "/pose": "geometry_msgs/msg/PoseStamped",
         "/img": "sensor_msgs/msg/CompressedImage", "/status": "rpa_interfaces/msg/VpsStatus"}


def _record(path, storage: str, close: bool = True) -> BagWriter:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    w = BagWriter(path, storage=storage, flush_period_s=0.05)
    for topic, msgtype in TYPES.items():
        w.add_topic(topic, msgtype)
    for i in range(5):
        w.write("/n", 1000 + i, store.serialize_cdr(store.types["std_msgs/msg/Float64"](data=float(i)),
                                                    "std_msgs/msg/Float64"))
    if close:
        w.close()
    return w


@pytest.mark.parametrize("how", ["closed", "reindexed"])
def test_mcap_channels_carry_the_types_rihs01_and_the_bag_says_jazzy(tmp_path, how):
    """As rosbag2 Jazzy writes them: each MCAP channel's ``topic_type_hash`` (read with the mcap library)
    equals the RIHS01 rosidl generated for its type, and metadata.yaml and the MCAP's embedded copy say
    ``ros_distro: jazzy``; also after a kill -9 (the file left unfinished) and ``reindex``."""
    from mcap.reader import make_reader

    from rpa_vision_bringup.recording import bag_state, reindex

    bag = tmp_path / "m"
    if how == "closed":
        _record(bag, "mcap")
    else:
        w = _record(bag, "mcap", close=False)
        assert wait_for(lambda: w.flushed_messages == 5, 10.0)
        w._writer.storage.bio.flush()
        mcap_file = next(bag.glob("*.mcap"))
        kept = mcap_file.read_bytes()
        w.close()
        mcap_file.write_bytes(kept)  # the file as the killed recorder left it: no summary, no footer
        assert bag_state(bag)
        reindex(bag)
    assert bag_state(bag) == ""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        embedded = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    # a killed recorder had written the channel of the one topic with messages; close() writes them all
    want = TYPES if how == "closed" else {"/n": TYPES["/n"]}
    assert set(channels) == set(want)
    for topic, msgtype in want.items():
        assert summary.schemas[channels[topic].schema_id].name == msgtype
        assert channels[topic].metadata["topic_type_hash"] == _rosidl_rihs01(msgtype), topic
        assert "offered_qos_profiles" in channels[topic].metadata
    [rosbag2] = embedded
    assert yaml.safe_load(rosbag2.metadata["serialized_metadata"])["ros_distro"] == "jazzy"
    assert [t["topic_metadata"]["type_description_hash"] for t in meta["topics_with_message_count"]] == \
        [_rosidl_rihs01(TYPES[t["topic_metadata"]["name"]]) for t in meta["topics_with_message_count"]]


def test_sqlite3_bag_says_jazzy(tmp_path):
    import sqlite3

    _record(tmp_path / "s", "sqlite3")
    con = sqlite3.connect(next((tmp_path / "s").glob("*.db3")))
    try:
        assert con.execute("SELECT ros_distro FROM schema").fetchall() == [("jazzy",)]
    finally:
        con.close()
    meta = yaml.safe_load((tmp_path / "s" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"
