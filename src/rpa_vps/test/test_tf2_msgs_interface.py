"""tf2_msgs as vps_node uses it (vendored in src/vendor_interfaces/tf2_msgs when the underlay lacks it):
the real package to every peer, i.e. the same RIHS01 type hashes (REP 2011) that DDS/Zenoh peers compare.

Upstream hashes (ros2/geometry2 tf2_msgs, ROS 2 Jazzy), as seen in public captures of real installs:
TFMessage in ``ros2 topic info -v /tf`` of robot_state_publisher and in rmw_zenoh liveliness tokens of
static_transform_publisher; TF2Error and TFMessage in golden-hash tables of other ROS 2 client
libraries; LookupTransform in a "golden Jazzy hashes" fixture list. They are checked against the type
descriptions rosidl generated here (``share/tf2_msgs/*/*.json``), and the message hashes also against
rosbags' ROS 2 Jazzy type store (an independent RIHS01 implementation over the upstream definitions).
FrameGraph.srv's hash was not found published; it is checked through its field layout only.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(os.environ.get("RPA_ROOT") or Path(__file__).resolve().parents[3])

UPSTREAM_RIHS01 = {
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "tf2_msgs/msg/TF2Error": "RIHS01_db2485e7d6a0ec75bf087e058ee45df682acc3a621ca7780503d10aac141809a",
    "tf2_msgs/action/LookupTransform":
        "RIHS01_0b8adf6bc0b5958879e3265b41a457e03558fe523890a81252c70eba97a82c5d",
}

UPSTREAM_FIELDS = {
    "TFMessage": {"transforms": "sequence<geometry_msgs/TransformStamped>"},
    "TF2Error": {"error": "uint8", "error_string": "string"},
}


def _hashes(package: str, kind: str, name: str) -> dict[str, str]:
    from ament_index_python.packages import get_package_share_directory

    doc = json.loads((Path(get_package_share_directory(package)) / kind / f"{name}.json").read_text())
    return {h["type_name"]: h["hash_string"] for h in doc["type_hashes"]}


@pytest.mark.parametrize("full", sorted(UPSTREAM_RIHS01))
def test_tf2_msgs_type_hashes_equal_upstream(full):
    _, kind, name = full.split("/")
    assert _hashes("tf2_msgs", kind, name)[full] == UPSTREAM_RIHS01[full]


@pytest.mark.parametrize("name", sorted(UPSTREAM_FIELDS))
def test_tf2_msgs_message_hashes_equal_rosbags_jazzy_store(name):
    """Every type a message description references too (TransformStamped, Header, Time, ...)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    hashes = _hashes("tf2_msgs", "msg", name)
    assert hashes, name
    for type_name, h in hashes.items():
        assert h == store.hash_rihs01(type_name), type_name


def test_referenced_geometry_types_are_the_underlays():
    """TFMessage's description embeds geometry_msgs' types with the hashes of the installed geometry_msgs."""
    hashes = _hashes("tf2_msgs", "msg", "TFMessage")
    for ref in ("TransformStamped", "Transform", "Vector3", "Quaternion"):
        full = f"geometry_msgs/msg/{ref}"
        assert hashes[full] == _hashes("geometry_msgs", "msg", ref)[full]


@pytest.mark.parametrize("name", sorted(UPSTREAM_FIELDS))
def test_tf2_msgs_field_layout_equals_upstream(name):
    import tf2_msgs.msg

    assert getattr(tf2_msgs.msg, name).get_fields_and_field_types() == UPSTREAM_FIELDS[name]


def test_tf2_error_constants_and_service_and_action_layout():
    from tf2_msgs.action import LookupTransform
    from tf2_msgs.msg import TF2Error
    from tf2_msgs.srv import FrameGraph

    codes = [TF2Error.NO_ERROR, TF2Error.LOOKUP_ERROR, TF2Error.CONNECTIVITY_ERROR, TF2Error.EXTRAPOLATION_ERROR,
             TF2Error.INVALID_ARGUMENT_ERROR, TF2Error.TIMEOUT_ERROR, TF2Error.TRANSFORM_ERROR]
    assert codes == list(range(7))
    assert FrameGraph.Request.get_fields_and_field_types() == {}
    assert FrameGraph.Response.get_fields_and_field_types() == {"frame_yaml": "string"}
    assert LookupTransform.Goal.get_fields_and_field_types() == {
        "target_frame": "string", "source_frame": "string", "source_time": "builtin_interfaces/Time",
        "timeout": "builtin_interfaces/Duration", "target_time": "builtin_interfaces/Time",
        "fixed_frame": "string", "advanced": "boolean"}
    assert LookupTransform.Result.get_fields_and_field_types() == {
        "transform": "geometry_msgs/TransformStamped", "error": "tf2_msgs/TF2Error"}
    assert LookupTransform.Feedback.get_fields_and_field_types() == {}


def test_tfmessage_cdr_is_what_rosbags_reads():
    """The bytes rclpy writes are a TFMessage to an independent CDR reader (rosbags, Jazzy types)."""
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage

    ts = TransformStamped()
    ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id = 7, 9, "odom"
    ts.child_frame_id = "base_link"
    ts.transform.translation.x, ts.transform.rotation.z, ts.transform.rotation.w = 1.5, 0.6, 0.8
    got = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(serialize_message(TFMessage(transforms=[ts])),
                                                             "tf2_msgs/msg/TFMessage")
    (back,) = got.transforms
    assert (back.header.frame_id, back.child_frame_id, back.header.stamp.sec) == ("odom", "base_link", 7)
    assert (back.transform.translation.x, back.transform.rotation.z, back.transform.rotation.w) == (1.5, 0.6, 0.8)


def test_this_workspace_builds_tf2_msgs_only_if_the_underlay_lacks_it():
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix("tf2_msgs")).resolve()
    underlay = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":")
                if p and not Path(p).resolve().is_relative_to((ROOT / "install").resolve())
                and (Path(p) / "share/ament_index/resource_index/packages/tf2_msgs").exists()]
    if underlay:
        assert not (ROOT / "install" / "tf2_msgs").exists()
        assert prefix == Path(underlay[0]).resolve()
    else:
        assert prefix == (ROOT / "install" / "tf2_msgs").resolve()
