"""The main job end to end, in separate processes over real ROS topics and a real MAVLink link."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros


def run_flight(tmp_path, *extra, duration=3):
    summary = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "rpa_vision_bringup.sim_flight", "--duration", str(duration), "--fps", "15",
         "--width", "640", "--height", "480", "--summary", str(summary), *extra],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(summary.read_text()), proc.stdout


def test_camera_profile_delivers_the_stream_between_processes(tmp_path):
    s, out = run_flight(tmp_path, "--profile", "camera")
    img = s["image"]
    assert s["requested_fps"] == 15
    assert img["frames"] >= 40          # ~3 s at 15 fps, counted from the first frame
    assert img["steady_rate_hz"] >= 14.25 and img["rate_hz"] > 10
    assert img["out_of_order"] == 0
    assert 0 < img["latency_median_ms"] < 1000  # stamps are capture times on the same clock
    assert "vps" not in s and "camera -> flight_monitor: received" in out


def test_full_flight_vps_accuracy_and_autopilot_link(tmp_path):
    # Six processes share two cores here: the image rate is the camera profile's test; this one
    # checks the chain (the VPS drops stale frames by design when it falls behind).
    bag = tmp_path / "bag"
    # 5 s at 15 fps: start-up losses (DDS discovery of the camera's topics) leave ample frames.
    s, out = run_flight(tmp_path, "--bag", str(bag), "--min-rate", "0.6", duration=5)
    vps, trk, ap = s["vps"], s["vps_track"], s["autopilot"]
    # Under load the VPS skips stale frames, so judge detection over the frames it processed.
    why = f"track {trk}\n{out[-2500:]}"
    assert trk["processed_frames"] >= 30 and trk["detection_rate"] >= 0.9 and trk["resets"] == 0, why
    assert vps["matched"] >= 30 and vps["matched"] >= trk["detected"] - 2, why   # every pose was recorded
    assert vps["percent_of_range_mean"] < 1.0          # centimetres at under a metre
    assert vps["rotation_error_mean_deg"] < 1.0
    assert ap["vision_position_estimates"] >= 40, why
    assert ap["covariance_all_zero"] == 0 and ap["covariance_unknown"] == 0
    assert ap["origin_set"] is True and ap["resets"] == 0
    assert ap["last_position_ned_m"][2] < 0          # NED: above the pad is negative down
    assert (bag / "metadata.yaml").is_file()
    assert "VISION_POSITION_ESTIMATE" in out


def test_sim_flight_rejects_bad_options_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "rpa_vision_bringup.sim_flight", "--fps", "0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("sim_flight: error: --duration, --fps, --width and --height must be")
