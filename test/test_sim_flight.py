"""The main job end to end: sim camera -> another process, over a real ROS topic."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros


def test_sim_flight_delivers_the_stream_between_processes(tmp_path):
    summary = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "rpa_vision_bringup.sim_flight", "--duration", "3", "--fps", "20",
         "--width", "640", "--height", "480", "--summary", str(summary)],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    s = json.loads(summary.read_text())
    assert s["requested_fps"] == 20
    assert s["frames"] >= 50          # ~3 s at 20 fps, counted from the first frame
    assert s["rate_hz"] >= 19.0
    assert s["out_of_order"] == 0
    assert 0 < s["latency_median_ms"] < 1000  # stamps are capture times on the same clock
    assert "sim_flight: received" in proc.stdout


def test_sim_flight_rejects_bad_options_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.sim_flight", "--fps", "0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "sim_flight: error: --duration, --fps, --width and --height must be positive"
