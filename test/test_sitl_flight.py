"""The production chain flying ArduPilot's real ArduCopter SITL on vision alone (GPS off).

Skipped, with the reason, where no SITL binary is found (``--sitl-binary``, ``$RPA_SITL_BINARY`` or
``../shared/sitl/arducopter``). The flight is real time: arm, take off to 1.5 m, hover 10 s, land, all
judged on SITL's own truth (SIM_STATE), and the bag read back with the project's rosbag2 reader."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from rpa_sim.sitl.runner import SitlNotFound, find_binary

pytestmark = pytest.mark.ros


def _sitl_or_skip():
    try:
        return find_binary()
    except SitlNotFound as exc:
        pytest.skip(f"no ArduCopter SITL: {exc}")


def test_missing_sitl_is_one_line_and_exit_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "rpa_sim.sim_flight", "--autopilot", "sitl", "--sitl-binary",
                        str(tmp_path / "nope")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Setting up SITL on Linux" in lines[0] and "Traceback" not in p.stderr


@pytest.mark.slow
def test_arm_take_off_hover_on_vision_and_land_on_real_arducopter(tmp_path):
    _sitl_or_skip()
    summary, bag = tmp_path / "s.json", tmp_path / "bag"
    p = subprocess.run([sys.executable, "-m", "rpa_sim.sim_flight", "--autopilot", "sitl", "--scenario", "smoke",
                        "--summary", str(summary), "--bag", str(bag), "--min-rate", "0.5"],
                       capture_output=True, text=True, timeout=400)
    # (the camera's rate is the main job's check; a test beside other work may render slower: the flight
    # is what is judged here)
    why = p.stdout[-4000:] + p.stderr[-3000:]
    assert summary.exists(), why
    s = json.loads(summary.read_text())
    checks = {c["check"]: c for c in s["verdict"]}
    assert p.returncode == 0 and all(c["passed"] for c in s["verdict"]), why
    f = s["figures"]
    # on SITL's truth: held within 10 cm (p95) of the point above the pad for 10 s, on vision alone
    assert f["hold_s"] >= 9.5 and f["samples"] >= 300, why
    assert f["horizontal_error_p95_m"] <= 0.10 and f["horizontal_error_max_m"] <= 0.20, why
    # EKF3 fused the estimates: every navigation flag on, and its position within 10 cm of the truth
    assert f["ekf"]["nav_flags_share"] == 1.0 and f["ekf_vs_truth"]["horizontal_p95_m"] < 0.10, why
    # it came down near the pad's centre and disarmed
    assert f["landing"]["touchdown_offset_m"] < 0.2 and "landed" in checks, why
    texts = [t for _, t in f["events"]]
    assert any("using external nav" in t for t in texts), texts
    # the bag: VPS vehicle poses in map, and the autopilot's own local position following them
    from rpa_common import names
    from rpa_vision_bringup.recording import read_bag

    poses = [m.msg for m in read_bag(bag, [names.resolve(names.VPS_VEHICLE_POSE_COV)])]
    local = [m.msg for m in read_bag(bag, [names.resolve(names.AUTOPILOT_LOCAL_POSITION)])]
    assert len(poses) > 300 and local, why
    top = max(p.pose.pose.position.z for p in poses)
    assert 1.4 < top < 1.8, top  # the VPS saw the 1.5 m climb (base_link above map, ENU)
    assert all(math.isfinite(p.pose.pose.position.x) for p in poses)
