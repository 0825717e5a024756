"""The interfaces cnn_node speaks: vision_msgs (vendored when the underlay lacks it) and Classify.srv.

The vendored vision_msgs must be the real package to every peer: same fields, hence the same
RIHS01 type hashes (REP 2011), which DDS/Zenoh peers compare. The expected hashes are the
ones rosidl generated for the upstream package (ros-perception/vision_msgs 4.x, ROS 2 Jazzy;
taken from its generated ``*__description.c``); they are checked against the type
descriptions rosidl generated here (``share/vision_msgs/msg/*.json``), whichever package
(vendored or underlay) is installed.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(os.environ.get("RPA_ROOT") or Path(__file__).resolve().parents[3])

UPSTREAM_RIHS01 = {
    "vision_msgs/msg/Classification": "RIHS01_f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143",
    "vision_msgs/msg/ObjectHypothesis": "RIHS01_51da43cec11c01957a64d1e05a24acd18aae7745ec30b74348ad5f6d634f7f90",
    "vision_msgs/msg/VisionInfo": "RIHS01_95d3116a17484ad91c9a2686e1d54890bbfc3ff6c6a2de137738c4950d45d284",
    # referenced types, as upstream's generated code expects them
    "std_msgs/msg/Header": "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    "builtin_interfaces/msg/Time": "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
}

# Field layout of upstream's .msg files (names and types, in order).
UPSTREAM_FIELDS = {
    "Classification": {"header": "std_msgs/Header", "results": "sequence<vision_msgs/ObjectHypothesis>"},
    "ObjectHypothesis": {"class_id": "string", "score": "double"},
    "VisionInfo": {"header": "std_msgs/Header", "method": "string", "database_location": "string",
                   "database_version": "int32"},
}


def _type_hashes(package: str, name: str) -> dict[str, str]:
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory(package)) / "msg" / f"{name}.json"
    doc = json.loads(path.read_text())
    return {h["type_name"]: h["hash_string"] for h in doc["type_hashes"]}


@pytest.mark.parametrize("name", sorted(UPSTREAM_FIELDS))
def test_vision_msgs_type_hashes_equal_upstream(name):
    hashes = _type_hashes("vision_msgs", name)
    assert hashes[f"vision_msgs/msg/{name}"] == UPSTREAM_RIHS01[f"vision_msgs/msg/{name}"]
    for ref, h in hashes.items():  # the referenced types (Header, Time, ObjectHypothesis) too
        assert h == UPSTREAM_RIHS01[ref], ref


@pytest.mark.parametrize("name", sorted(UPSTREAM_FIELDS))
def test_vision_msgs_field_layout_equals_upstream(name):
    import vision_msgs.msg

    cls = getattr(vision_msgs.msg, name)
    assert cls.get_fields_and_field_types() == UPSTREAM_FIELDS[name]


def test_vision_msgs_messages_round_trip_through_serialization():
    from rclpy.serialization import deserialize_message, serialize_message
    from vision_msgs.msg import Classification, ObjectHypothesis

    msg = Classification()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, "cam"
    msg.results = [ObjectHypothesis(class_id="dog", score=0.75), ObjectHypothesis(class_id="cat", score=0.25)]
    back = deserialize_message(serialize_message(msg), Classification)
    assert back == msg


def test_classify_srv_fields():
    from rpa_interfaces.srv import Classify

    assert Classify.Request.get_fields_and_field_types() == {
        "image": "sensor_msgs/Image", "roi": "sensor_msgs/RegionOfInterest", "top_k": "uint32"}
    assert Classify.Response.get_fields_and_field_types() == {
        "success": "boolean", "message": "string", "labels": "sequence<string>",
        "class_ids": "sequence<int32>", "scores": "sequence<float>", "latency_ms": "float"}


# ---- ./rpa's vendored-package skip -------------------------------------------------------------
def _vendored_skips(ament_prefix_path: str, root: Path) -> list[str]:
    """Run ./rpa's vendored_skips function alone (extracted from the script) for a given root."""
    script = (ROOT / "rpa").read_text()
    start = script.index("vendored_skips() {")
    end = script.index("\n}\n", start) + 3
    cmd = f'set -euo pipefail\nROOT="$1"\n{script[start:end]}\nvendored_skips\n'
    out = subprocess.run(["bash", "-c", cmd, "bash", str(root)], capture_output=True, text=True, check=True,
                         env={**os.environ, "AMENT_PREFIX_PATH": ament_prefix_path}, timeout=10)
    return out.stdout.split()


def _prefix_with(tmp: Path, name: str, *packages: str) -> Path:
    prefix = tmp / name
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    for p in packages:
        (index / p).touch()
    return prefix


def test_vendored_package_is_skipped_only_when_the_underlay_has_it(tmp_path):
    root = tmp_path / "ws"
    for pkg in ("vision_msgs", "tf2_msgs"):  # two vendored packages: the mechanism is per package
        d = root / "src" / "vendor_interfaces" / pkg
        d.mkdir(parents=True)
        (d / "package.xml").write_text("<package/>")
    (root / "src" / "vendor_interfaces" / "not_a_package").mkdir()
    plain = _prefix_with(tmp_path, "venv", "std_msgs", "sensor_msgs")
    with_vision = _prefix_with(tmp_path, "opt_ros_jazzy", "std_msgs", "vision_msgs")
    own = _prefix_with(root / "install", "vision_msgs", "vision_msgs", "tf2_msgs")  # our own build

    assert _vendored_skips(str(plain), root) == []
    assert _vendored_skips(f"{plain}:{with_vision}", root) == ["vision_msgs"]
    # our own install/ (sourced earlier) does not count as the underlay
    assert _vendored_skips(f"{own}:{plain}", root) == []
    both = _prefix_with(tmp_path, "other", "tf2_msgs")
    assert sorted(_vendored_skips(f"{with_vision}:{both}", root)) == ["tf2_msgs", "vision_msgs"]
    assert _vendored_skips("", root) == []


def test_this_workspace_builds_vision_msgs_only_if_the_underlay_lacks_it():
    """Whichever way ./rpa decided, exactly one vision_msgs is on the path, and it is importable."""
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix("vision_msgs")).resolve()
    underlay = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":")
                if p and not Path(p).resolve().is_relative_to((ROOT / "install").resolve())
                and (Path(p) / "share/ament_index/resource_index/packages/vision_msgs").exists()]
    if underlay:
        assert not (ROOT / "install" / "vision_msgs").exists()
        assert prefix == Path(underlay[0]).resolve()
    else:
        assert prefix == (ROOT / "install" / "vision_msgs").resolve()
