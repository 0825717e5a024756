import subprocess
import sys
import textwrap

import pytest

from rpa_vision_bringup.bringup_config import BringupError, load, parse


def write(tmp_path, text):
    p = tmp_path / "b.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def test_parse_builds_ros2_run_commands_with_params_file_and_namespace(tmp_path):
    (tmp_path / "vps.yaml").write_text("vps:\n  ros__parameters: {}\n")
    b = load(write(tmp_path, """
        namespace: uav1
        env: {RPA_X: 1}
        processes:
          - name: mon
            package: rpa_vision_bringup
            executable: flight_monitor
            params: {expected_fps: 15.0, image_topic: camera/image_raw}
            params_file: vps.yaml
            respawn: true
    """))
    assert b.namespace == "uav1" and b.env == {"RPA_X": "1"} and b.respawn == {"mon": True}
    cmd = b.processes[0].command()
    assert cmd[0].endswith("/lib/rpa_vision_bringup/flight_monitor")
    i = cmd.index("--ros-args")
    assert cmd[i + 1:i + 3] == ["-r", "__node:=mon"]
    assert ["--params-file", str(tmp_path / "vps.yaml")] == cmd[i + 3:i + 5]
    assert "expected_fps:=15.0" in cmd and "__ns:=/uav1" in cmd


@pytest.mark.parametrize(("text", "msg"), [
    ("processes: []", "non-empty 'processes'"),
    ("processes: [{name: a, package: p}]", "'executable' is required"),
    ("processes: [{name: a, package: p, executable: e, colour: red}]", "unknown key(s) colour"),
    ("processes: [{name: a, package: p, executable: e}, {name: a, package: p, executable: e}]", "duplicate"),
    ("processes: [{name: a, package: p, executable: e, params_file: nope.yaml}]", "params_file not found"),
    ("launch: x\nprocesses: [{name: a, package: p, executable: e}]", "unknown key(s) launch"),
])
def test_bad_files_are_refused_with_a_reason(tmp_path, text, msg):
    import yaml

    with pytest.raises(BringupError) as e:
        parse(yaml.safe_load(text), tmp_path)
    assert msg in str(e.value)


def test_bringup_cli_check_and_missing_file(tmp_path):
    f = write(tmp_path, """
        processes:
          - {name: mon, package: rpa_vision_bringup, executable: flight_monitor}
    """)
    out = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(f), "--check"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("mon: /") and "__node:=mon" in out.stdout
    assert "__ns:=" not in out.stdout
    ns = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(f), "--check",
                         "--namespace", "/uav2/"], capture_output=True, text=True, timeout=60)
    assert ns.returncode == 0 and "__ns:=/uav2" in ns.stdout.split(), ns.stdout
    ns = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(f), "--check",
                         "--namespace", "uav-2"], capture_output=True, text=True, timeout=60)
    assert ns.returncode == 2 and "namespace 'uav-2'" in ns.stderr and "Traceback" not in ns.stderr
    bad = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(tmp_path / "none.yaml")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip() == f"bringup: error: bring-up file not found: {tmp_path / 'none.yaml'}"


def test_package_paths_resolve_through_the_ament_index_and_name_a_missing_package(tmp_path):
    from pathlib import Path

    from ament_index_python.packages import get_package_share_directory

    from rpa_vision_bringup.bringup_config import resolve_path

    share = Path(get_package_share_directory("rpa_vision_bringup"))
    assert resolve_path("package://rpa_vision_bringup/config/pi_vps.yaml", tmp_path) == share / "config/pi_vps.yaml"
    assert resolve_path("rel.yaml", tmp_path) == tmp_path / "rel.yaml"
    with pytest.raises(BringupError, match=r"^package://nope/b.yaml: package 'nope' not found$"):
        resolve_path("package://nope/b.yaml", tmp_path)


def test_a_node_that_refuses_its_configuration_is_not_respawned(tmp_path):
    """pi_vps's camera with a camera_info file that does not exist: one clear line, exit 2, no restart loop."""
    f = write(tmp_path, f"""
        processes:
          - name: camera
            package: rpa_camera
            executable: camera_node
            params: {{source: sim, fps: 5.0, camera_info_url: {tmp_path / "missing.yaml"}}}
            respawn: true
    """)
    proc = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(f), "--duration", "20"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "restarting in" not in proc.stdout
    [line] = [ln for ln in proc.stdout.splitlines() if ln.startswith("bringup: camera")]
    assert "refused to start (exit code 2" in line and "missing.yaml" in line, proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr
