"""rpa_common.ros2run.ros_value: the one formatter of ``-p name:=value`` (bring-up runner and test helpers).

rcl reads a ``-p`` value as YAML, so PyYAML's reading is the reference; the end-to-end test
has a real node (vps_node) take string parameters that unquoted would turn into an
integer and a bool, and reads them back through its parameter service.
"""

from __future__ import annotations

import pytest
import yaml
from rpa_common.ros2run import ros_value

TRICKY = ["0", "true", "1e3", "", "a: b", "null", "~", "[1]", "x,y", "it's", "- a", "0x10", "sim",
          "/dev/video0", "udpout:127.0.0.1:14550", "package://rpa_vps/config/x.yaml"]


def test_ros_value_quotes_what_yaml_would_misread():
    assert ros_value(True) == "true"
    assert ros_value([1, 2.5]) == "[1,2.5]"
    assert ros_value("udpout:127.0.0.1:14550") == "udpout:127.0.0.1:14550"  # YAML reads it as a string
    assert ros_value("a: b") == "'a: b'"
    assert ros_value("") == "''"
    assert ros_value("sim") == "sim"
    assert ros_value("0") == "'0'"          # a V4L2 index given as a string parameter stays a string
    assert ros_value("true") == "'true'"
    assert ros_value("/dev/video0") == "/dev/video0"
    # in a list (YAML flow context) a ':' is quoted: rcl refused -p 'topic_types:=[a:std_msgs/msg/String]'
    assert ros_value(["nothing/here:std_msgs/msg/String", "x"]) == "['nothing/here:std_msgs/msg/String',x]"
    assert ros_value("udpout:127.0.0.1:14550") == "udpout:127.0.0.1:14550"  # alone it stays plain


@pytest.mark.parametrize("value", [*TRICKY, 7, -2.5, False, [1, 2], [0.5, -1.0], ["a", "0"], TRICKY])
def test_yaml_reads_back_the_value_given(value):
    got = yaml.safe_load(ros_value(value))
    assert got == (list(value) if isinstance(value, tuple) else value) and type(got) is type(value)


@pytest.mark.ros
def test_a_node_gets_string_parameters_that_look_like_numbers_as_strings():
    """With the test helper's old formatter (``str(v)``) vps_node got map_frame_id 0 (an integer) and
    refused to start; now it runs with the strings."""
    from rclpy.parameter_client import AsyncParameterClient
    from rpa_common.testing import node_process, ros_context, wait_for

    with node_process("rpa_vps", "vps_node", params={"map_frame_id": "0", "camera_frame_id": "true"}) as proc, \
            ros_context("ros_value_e2e") as node:
        assert wait_for(lambda: node.count_subscribers("camera/image_raw") > 0 or proc.poll() is not None, 20.0)
        assert proc.poll() is None, proc.output_lines
        client = AsyncParameterClient(node, "vps_node")
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.get_parameters(["map_frame_id", "camera_frame_id"])
        assert wait_for(future.done, 10.0)
        assert [v.string_value for v in future.result().values] == ["0", "true"]
