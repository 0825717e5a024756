"""The main job end to end, in separate processes over real ROS topics and a real MAVLink link."""

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rpa_common.testing import ros_context, wait_for

pytestmark = pytest.mark.ros


def run_flight(tmp_path, *extra, duration=3):
    summary = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "rpa_sim.sim_flight", "--duration", str(duration), "--fps", "15",
         "--width", "640", "--height", "480", "--summary", str(summary), *extra],
        capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(summary.read_text()), proc.stdout


def test_camera_profile_delivers_the_stream_between_processes(tmp_path):
    s, out = run_flight(tmp_path, "--profile", "camera", "--timing", "realtime")
    img = s["image"]
    assert s["requested_fps"] == 15 and s["timing"] == "realtime" and img["clock"] == "wall"
    assert [c["check"] for c in s["verdict"]] == ["processes", "image rate"]
    assert all(c["passed"] for c in s["verdict"]) and "verdict PASS" in out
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
    # Readiness comes from the graph; on simulated time the recorder's and bridge's timers must not
    # wait for /clock (which starts with the camera), or the camera would start 15 s late, unready.
    assert "not ready" not in out, out[:2000]
    # The default runs on simulated time: every node followed /clock, and the verdict says what it judged.
    assert s["timing"] == "sim_time" and s["image"]["clock"] == "sim_time"
    assert s["image"]["stream_rate_hz"] >= 0.95 * 15
    assert 0 < trk["latency_median_ms"] < 1000, trk  # processing latency on a steady clock, not /clock ticks
    # the report gives the p95 beside the median (issue 21 item 5), and the per-path split covers every frame
    assert trk["latency_median_ms"] <= trk["latency_p95_ms"] < 1000, trk
    assert f"latency p50 {trk['latency_median_ms']:.1f} ms / p95 {trk['latency_p95_ms']:.1f} ms" in out
    assert sum(v["frames"] for v in trk["latency_by_path"].values()) == trk["processed_frames"]
    assert [c["check"] for c in s["verdict"]] == ["processes", "image rate", "VPS", "autopilot"]
    assert all(c["passed"] for c in s["verdict"]), s["verdict"]


def _pids_in_domain(domain: str, needle: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() in env and needle in cmd:
            pids.append(int(d.name))
    return pids


def test_a_child_that_dies_fails_the_flight_and_its_log_tail_is_printed(tmp_path):
    """Issue 9: a dead child must fail the flight with the end of its log, without --verbose."""
    domain = str(random.randint(100, 140))
    proc = subprocess.Popen(
        [sys.executable, "-m", "rpa_sim.sim_flight", "--profile", "camera", "--duration", "60",
         "--fps", "10", "--width", "320", "--height", "240"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "ROS_DOMAIN_ID": domain})
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        # Ready from the graph: once an image arrives here, the camera is up (and has logged its start-up lines).
        from rpa_common.qos import SENSOR_QOS
        from sensor_msgs.msg import Image

        with ros_context("flight_watch", domain_id=int(domain)) as node:
            images: list = []
            node.create_subscription(Image, "/camera/image_raw", images.append, SENSOR_QOS)
            assert wait_for(lambda: bool(images) or proc.poll() is not None, 90), lines
        assert images, lines
        pids = _pids_in_domain(domain, "__node:=camera")
        assert pids, "no camera process found"
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        proc.wait(90)
        reader.join(5)
        out, err = "".join(lines), proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 1, out + err
    assert "camera exited early with exit code -9; the end of its log:" in err
    assert "[camera]" in err and "camera_node:" in err, err  # its own start-up line, shown without --verbose


def test_sim_flight_rejects_bad_options_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "rpa_sim.sim_flight", "--fps", "0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("sim_flight: error: --duration, --fps, --width and --height must be")


def test_a_killed_runner_leaves_no_orphaned_nodes(tmp_path):
    """kill -9 of a bring-up (sim_flight, bringup, a benchmark) must not leave its nodes running."""
    script = tmp_path / "run.py"
    script.write_text(
        "import sys, time\n"
        "from rpa_vision_bringup.runner import ProcessSpec, Runner\n"
        "r = Runner()\n"
        "p = r.start(ProcessSpec('ap', 'rpa_mavlink_bridge', 'sim_autopilot', args=['--url', 'udpin:127.0.0.1:0']))\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    time.sleep(1.0)  # it must be running on its own before the runner is killed
    assert Path(f"/proc/{child}").exists() and not gone_now(child), "the node did not start"
    parent.kill()
    parent.wait(10)

    try:
        assert wait_for(lambda: gone_now(child), 20), f"node {child} outlived its killed runner"
    finally:
        if not gone_now(child):
            os.kill(child, signal.SIGKILL)


def gone_now(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"  # a zombie waiting to be reaped
    except OSError:
        return True
