"""Issue 23 item 3: the main job's own bag replays. ``./rpa sim --bag DIR`` records the camera's images
(camera/image_raw/compressed, the camera's JPEG) beside camera_info; camera_node ``source:=bag://DIR``
plays them back with their original stamps through a fresh vps_node, whose poses are compared, stamp by
stamp, with the ones the flight recorded (same board, same frames; the replayed ones went through the JPEG)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rpa_common.geometry import Pose
from rpa_common.qos import RELIABLE_QOS
from rpa_common.stamps import header_stamp_ns
from rpa_common.testing import node_process, ros_context, wait_for, watch_diagnostics

from rpa_vision_bringup.recording import read_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BOARD = {"board_inner_cols": 9, "board_inner_rows": 6, "board_square_size_m": 0.04}  # sim_flight's board


def _pose(m) -> Pose:
    p, o = m.pose.position, m.pose.orientation
    return Pose.from_quaternion([o.x, o.y, o.z, o.w], [p.x, p.y, p.z])


def test_the_main_jobs_bag_replays_through_a_fresh_vps_node(tmp_path: Path) -> None:
    bag = tmp_path / "flight"
    proc = subprocess.run([sys.executable, "-m", "rpa_sim.sim_flight", "--duration", "4", "--fps", "15",
                           "--width", "640", "--height", "480", "--bag", str(bag)],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    images = [header_stamp_ns(m.msg) for m in read_bag(bag, ["/camera/image_raw/compressed"])]
    recorded = {header_stamp_ns(m.msg): _pose(m.msg) for m in read_bag(bag, ["/vps/target/pose"])}
    assert len(images) >= 20 and len(recorded) >= 20, (len(images), len(recorded))
    assert sum(1 for _ in read_bag(bag, ["/camera/camera_info"])) >= len(images) // 2

    got: dict[int, Pose] = {}
    with ros_context("sim_bag_replay_test") as node:
        node.create_subscription(PoseStamped, "/vps/target/pose",
                                 lambda m: got.setdefault(header_stamp_ns(m), _pose(m)), RELIABLE_QOS)
        vps_diag = watch_diagnostics(node, "vps_node: vps")

        def replayed() -> bool:  # every image reached the VPS, and every pose it published reached us
            n = {k: int(vps_diag.get(k, "0")) for k in ("frames_received", "poses_published")}
            return n["frames_received"] >= len(images) and len(got) >= n["poses_published"]

        with node_process("rpa_vps", "vps_node", params=BOARD) as vps:
            # the first replayed pose must find this test subscribed (no frame before the match)
            assert wait_for(lambda: node.count_publishers("/vps/target/pose") > 0, 60.0), vps.output_lines[-3:]
            with node_process("rpa_camera", "camera_node", params={
                    "source": f"bag://{bag}", "fps": 5.0, "wait_for_subscribers": 1}) as cam:
                # 5 fps, slower than the VPS runs here: it can process every replayed frame
                assert wait_for(replayed, 120.0), (len(got), dict(vps_diag), cam.output_lines[-3:],
                                                   vps.output_lines[-3:])

    assert set(got) <= set(images)  # the replayed poses carry the recorded images' stamps
    both = sorted(set(got) & set(recorded))
    in_bag = set(recorded) & set(images)  # the recorded poses whose images the bag holds
    # a loaded machine may make the VPS drop a frame as stale (it keeps the newest), so most, not all
    assert len(both) >= 0.7 * len(in_bag), (len(both), len(in_bag), dict(vps_diag))
    d_mm = np.array([1e3 * got[s].distance_to(recorded[s]) for s in both])
    d_deg = np.array([np.degrees(got[s].rotation_angle_to(recorded[s])) for s in both])
    # the same board in the same frames, once more through a JPEG (camera_node's, quality 80, of frames the sim
    # camera already JPEG'd at 80: nearly idempotent). Seen: median 0.0, max 0.0009 mm and 0.0004 deg
    assert np.median(d_mm) < 0.1 and d_mm.max() < 2.0, (np.median(d_mm), d_mm.max())
    assert np.median(d_deg) < 0.01 and d_deg.max() < 0.2, (np.median(d_deg), d_deg.max())
    # and against the independent reference the bag also holds: the renderer's truth at each stamp
    truth = {header_stamp_ns(m.msg): _pose(m.msg) for m in read_bag(bag, ["/camera/ground_truth/target_pose"])}
    err_mm = [1e3 * got[s].distance_to(truth[s]) for s in got if s in truth]
    assert len(err_mm) >= 0.7 * len(got) and max(err_mm) < 10.0, (len(err_mm), max(err_mm, default=None))

