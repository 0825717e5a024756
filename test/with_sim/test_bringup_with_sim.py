"""The bring-up runner with a process of rpa_sim: ``bringup`` respawns the autopilot stand-in, run under
its old name (``rpa_mavlink_bridge sim_autopilot``, an alias of ``rpa_sim sim_autopilot``), and stops cleanly.
And the moved executables' old names: each runs the rpa_sim one, and says so in one line where rpa_sim is
not installed."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rpa_common.testing import resolve

pytestmark = pytest.mark.ros


def test_bringup_cli_respawns_and_stops_cleanly(tmp_path):
    f = tmp_path / "b.yaml"
    f.write_text(textwrap.dedent("""
        processes:
          - name: ap
            package: rpa_mavlink_bridge
            executable: sim_autopilot
            args: [--duration, "0.3", --url, "udpout:127.0.0.1:9"]
            respawn: true
    """))
    proc = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.bringup_cli", str(f), "--duration", "5"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("ap exited with code 0; restarting") >= 2
    assert "restarting in 2 s" in proc.stdout  # the backoff doubles
    assert proc.stdout.rstrip().endswith("bringup: stopped")


@pytest.mark.parametrize(("package", "executable", "usage"), [
    ("rpa_mavlink_bridge", "sim_autopilot", "usage: sim_autopilot"),
    ("rpa_vision_bringup", "sim_flight", "usage: sim_flight"),
])
def test_the_old_names_run_the_rpa_sim_executables(package, executable, usage):
    old, new = resolve(package, executable), resolve("rpa_sim", executable)
    assert Path(old).parent.name == package and Path(new).parent.name == "rpa_sim"
    got = subprocess.run([sys.executable, old, "--help"], capture_output=True, text=True, timeout=60)
    want = subprocess.run([sys.executable, new, "--help"], capture_output=True, text=True, timeout=60)
    assert got.returncode == want.returncode == 0, got.stderr
    assert got.stdout.startswith(usage) and got.stdout == want.stdout  # the very same program
    paths = os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)
    env = {**os.environ, "AMENT_PREFIX_PATH": os.pathsep.join(p for p in paths if Path(p).name != "rpa_sim")}
    alone = subprocess.run([sys.executable, old, "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert alone.returncode == 2 and alone.stdout == "", alone
    assert alone.stderr == (f"{package} {executable}: error: {executable} now lives in rpa_sim, which is not "
                            f"installed (build and source a workspace with src/rpa_sim; ros2 run rpa_sim "
                            f"{executable})\n")
