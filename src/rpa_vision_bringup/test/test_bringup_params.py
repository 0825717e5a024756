"""recorder and flight_monitor: every parameter is read-only (each is read once at start-up), so
`ros2 param set` through /<node>/set_parameters is refused with a reason instead of "succeeding"
and changing nothing; a bad value at start-up is one line and exit code 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from rpa_common.testing import node_process, resolve, ros_context, set_parameters

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(("executable", "node_name", "params", "change"), [
    ("recorder", "recorder", {"topics": ["/nothing_here"]}, {"flush_period_s": 5.0}),
    ("flight_monitor", "flight_monitor", {}, {"report_period_s": 5.0}),
])
def test_read_only_parameters_are_refused_by_set_parameters(tmp_path: Path, executable, node_name, params, change):
    if executable == "recorder":
        params = {**params, "output": str(tmp_path / "bag")}
    with node_process("rpa_vision_bringup", executable, params=params) as proc, ros_context("params_client") as node:
        (r,) = set_parameters(node, f"/{node_name}", change)
        assert not r.successful, "".join(proc.output_lines)
        assert "read-only" in r.reason and next(iter(change)) in r.reason
        assert proc.poll() is None


@pytest.mark.parametrize(("executable", "param", "line"), [
    ("recorder", "storage:=zip", "parameter 'storage' is 'zip'; expected one of mcap, sqlite3"),
    ("flight_monitor", "report_period_s:=0.0", "parameter 'report_period_s' is 0.0; it must be >= 0.1"),
])
def test_a_bad_start_up_value_is_one_line_and_exit_2(executable, param, line):
    r = subprocess.run([resolve("rpa_vision_bringup", executable), "--ros-args", "-p", param],
                       capture_output=True, text=True, timeout=60)
    lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].endswith(line), lines
