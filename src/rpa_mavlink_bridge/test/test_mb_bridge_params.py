"""bridge_node's parameters: one table, every parameter read-only (the link and the bridge are
built from them once), so `ros2 param set` through /mavlink_bridge/set_parameters is refused with
a reason; a bad start-up value is one line and exit code 2; --help lists the whole table."""

from __future__ import annotations

import subprocess

import pytest
from rpa_common.testing import free_port, node_process, resolve, ros_context, set_parameters

from rpa_mavlink_bridge.bridge_node import PARAMETERS

pytestmark = pytest.mark.ros


def test_set_parameters_is_refused_for_the_read_only_parameters():
    params = {"url": f"udpin:127.0.0.1:{free_port()}"}
    with node_process("rpa_mavlink_bridge", "bridge_node", params=params) as proc, ros_context("mb_params") as node:
        for name, value in (("rate_cap_hz", 10.0), ("require_autopilot", False)):
            (r,) = set_parameters(node, "/mavlink_bridge", {name: value})
            assert not r.successful and "read-only" in r.reason and name in r.reason, "".join(proc.output_lines)
        assert proc.poll() is None


@pytest.mark.parametrize(("param", "line"), [
    ("rate_cap_hz:=500.0", "parameter 'rate_cap_hz' is 500.0; it must be <= 100.0"),
    ("input_type:=twist", "parameter 'input_type' is 'twist'; expected one of pose_cov, pose"),
    ("baud:=9600.0", "parameter 'baud' must be an integer, got 9600.0, a float"),
])
def test_a_bad_start_up_value_is_one_line_and_exit_2(param, line):
    r = subprocess.run([resolve("rpa_mavlink_bridge", "bridge_node"), "--ros-args", "-p", param],
                       capture_output=True, text=True, timeout=60)
    lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].endswith(line), lines


def test_help_lists_every_parameter_of_the_table():
    r = subprocess.run([resolve("rpa_mavlink_bridge", "bridge_node"), "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    for p in PARAMETERS:
        assert f"\n  {p.name} ({p.kind}; default" in r.stdout, p.name
