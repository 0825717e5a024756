"""Issue 22 item 5 (fault F): a parameter that no node declares is an error, in every node.

`signing_key_fle:` in the YAML left the bridge running with signing off and no warning. Each node here
is started as a user would start it (its installed executable, `-p` or `--params-file`) and must refuse to
start: exit code 2 and one line that names the closest declared parameter.
"""

from __future__ import annotations

import subprocess

import pytest
from rpa_common.testing import resolve

pytestmark = pytest.mark.ros

NODES = [  # package, executable, misspelled name, the name it should suggest
    ("rpa_camera", "camera_node", "camera_info_ur", "camera_info_url"),
    ("rpa_vps", "vps_node", "board_inner_col", "board_inner_cols"),
    ("rpa_mavlink_bridge", "bridge_node", "signing_key_fle", "signing_key_file"),
    ("rpa_sensor_quality", "sensor_quality_node", "camera_db_fle", "camera_db_file"),
    ("rpa_cnn", "cnn_node", "model_pth", "model_path"),
    ("rpa_vision_bringup", "flight_monitor", "expected_fsp", "expected_fps"),
    ("rpa_vision_bringup", "recorder", "topcs", "topics"),
]


def run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def one_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.mark.parametrize(("package", "exe", "wrong", "right"), NODES, ids=[n[1] for n in NODES])
def test_a_misspelled_p_parameter_stops_the_node_naming_the_closest_one(package, exe, wrong, right):
    line = one_line(run([resolve(package, exe), "--ros-args", "-p", f"{wrong}:=x"]))
    assert line.endswith(f"unknown parameter '{wrong}' for {line.split(' for ')[1].split(';')[0]}; "
                         f"did you mean '{right}'?"), line
    assert line.startswith(f"{exe}: error: unknown parameter '{wrong}'")


@pytest.mark.parametrize(("package", "exe", "wrong", "right"), NODES, ids=[n[1] for n in NODES])
def test_a_misspelled_parameter_in_a_params_file_stops_the_node(tmp_path, package, exe, wrong, right):
    f = tmp_path / "params.yaml"
    f.write_text(f"/**:\n  ros__parameters:\n    use_sim_time: false\n    {wrong}: 'x'\n")
    line = one_line(run([resolve(package, exe), "--ros-args", "--params-file", str(f)]))
    assert f"unknown parameter '{wrong}'" in line and f"did you mean '{right}'?" in line, line


def test_a_name_far_from_any_parameter_points_at_help():
    line = one_line(run([resolve("rpa_mavlink_bridge", "bridge_node"), "--ros-args", "-p", "zzzz:=1"]))
    assert "unknown parameter 'zzzz'" in line and "--help" in line


def test_the_sim_autopilot_takes_no_ros_parameter_and_says_so():
    line = one_line(run([resolve("rpa_mavlink_bridge", "sim_autopilot"), "--duration", "0.1",
                         "--ros-args", "-p", "url:=udpout:127.0.0.1:1"]))
    assert "unknown parameter 'url': sim_autopilot takes no ROS parameters" in line, line
