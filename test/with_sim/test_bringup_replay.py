"""Issue 13 item 7, end to end: a short simulated flight (rpa_sim's camera, source:=sim; hence a
cross-package test) is recorded with its images; the bag is played back (camera_node ``source:=bag://``)
through a fresh vps_node with another parameter, recorded again, and ``analyze_flight NEW --compare OLD``
matches the two runs frame by frame by the original stamps."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from rpa_common.stamps import header_stamp_ns
from rpa_common.testing import node_process, ros_context, wait_for, watch_diagnostics

from rpa_vision_bringup.analyze_cli import main as analyze_main
from rpa_vision_bringup.recorder_node import recording_topics
from rpa_vision_bringup.recording import read_bag

pytestmark = pytest.mark.ros

BOARD = {"board_inner_cols": 9, "board_inner_rows": 6, "board_square_size_m": 0.04}
TOPICS = ["camera/image_raw", "camera/camera_info", "camera/ground_truth/target_pose", "vps/target/pose",
          "vps/vehicle/pose", "vps/status", "/clock"]
POSES = 30


def _run(node, bag: Path, camera: dict, vps: dict, until) -> None:
    """Recorder, vps_node and camera_node (the camera last up, first down) until ``until(status
    messages seen, vps_node's diagnostics)``."""
    from rpa_common.qos import RELIABLE_QOS

    from rpa_interfaces.msg import VpsStatus

    seen = []
    sub = node.create_subscription(VpsStatus, "/vps/status", seen.append, RELIABLE_QOS)
    diag = watch_diagnostics(node, "recorder: recorder")
    vps_diag = watch_diagnostics(node, "vps_node: vps")
    rec_params = {"output": str(bag), "topics": TOPICS, "discovery_period_s": 0.1, "flush_period_s": 0.2}
    try:
        with node_process("rpa_vision_bringup", "recorder", params=rec_params) as rec:
            assert wait_for(lambda: bool(diag), 40.0), rec.output_lines  # up (the camera waits for it and the VPS)
            with node_process("rpa_vps", "vps_node", params={**BOARD, **vps}) as vps_proc:
                # the recorder subscribes to a topic as it discovers its publisher: the camera starts once
                # it records the poses, or a late discovery loses the first ones (seen: 17 of 30 replayed)
                assert wait_for(lambda: "/vps/target/pose" in recording_topics(diag), 40.0), \
                    (dict(diag), vps_proc.output_lines[-3:])
                with node_process("rpa_camera", "camera_node", params={"wait_for_subscribers": 2, **camera}) as cam:
                    assert wait_for(lambda: until(seen, vps_diag), 60.0), \
                        (len(seen), dict(vps_diag), cam.output_lines[-3:])
        assert rec.returncode == 0, rec.output_lines
    finally:
        node.destroy_subscription(sub)


def _stamps(bag: Path, topic: str) -> list[int]:
    return [header_stamp_ns(m.msg) for m in read_bag(bag, [topic])]


def test_a_recorded_flight_replayed_through_a_new_vps_is_compared_frame_by_frame(tmp_path: Path, capsys) -> None:
    old, new = tmp_path / "flight", tmp_path / "replay"
    with ros_context("replay_test") as node:
        sim = {"source": "sim", "fps": 10.0, "width": 640, "height": 360, "sim_trajectory": "approach",
               "sim_distance_m": 0.8, "sim_timing": "sim_time", **BOARD}
        _run(node, old, sim, {}, lambda seen, _: sum(s.detected for s in seen) >= POSES)
        images = _stamps(old, "/camera/image_raw")
        # the recorder subscribes best effort: on a loaded machine it may miss some 640x360 images
        assert len(images) >= POSES // 2
        # the replay: every recorded image through a vps_node with another search width, paced by the stamps
        def replayed(_, vps_diag):  # every image reached the VPS, and each was processed, stale or refused
            n = {k: int(vps_diag.get(k, "0")) for k in ("frames_received", "frames_processed",
                                                         "frames_dropped_stale", "no_camera_info")}
            return n["frames_received"] >= len(images) and \
                n["frames_processed"] + n["frames_dropped_stale"] + n["no_camera_info"] >= n["frames_received"]

        _run(node, new, {"source": f"bag://{old}", "fps": 0.0}, {"detector_search_width_px": 320}, replayed)

    replayed = _stamps(new, "/camera/image_raw")
    assert replayed == images  # the original stamps, every frame, in order
    assert _stamps(new, "/camera/ground_truth/target_pose") == _stamps(old, "/camera/ground_truth/target_pose")
    params = tmp_path / "vps.yaml"
    params.write_text(yaml.safe_dump({"vps_node": {"ros__parameters": BOARD}}))
    out = tmp_path / "ana"
    assert analyze_main([str(new), "--compare", str(old), "--out", str(out), "--vps-params", str(params),
                         "--tolerance-ms", "0.001"]) == 0
    printed = capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    c = rep["compare"]["target"]
    old_poses = _stamps(old, "/vps/target/pose")
    n_old = len(set(old_poses) & set(images))  # the old poses whose images are in the bag
    # the recorder subscribes best effort, so under load it may miss poses as it misses images; paced by
    # the stamps, a loaded machine makes the VPS drop some frames as stale (it keeps the newest)
    assert c["old_poses"] == len(old_poses) >= POSES // 2 and c["both"] >= 0.7 * n_old, (c, n_old)
    assert set(_stamps(new, "/vps/target/pose")) <= set(images)  # the new poses carry the recorded stamps
    # the same images: the new search width finds nearly the same corners (sub-mm median, mm at worst)
    assert c["position_difference_m"]["3d"]["median"] < 1e-3 and c["position_difference_m"]["3d"]["max"] < 0.01, c
    assert rep["compare"]["vehicle"]["both"] == c["both"]
    # the replay has the ground truth, so its own accuracy too; both bags run on the sim clock
    assert rep["accuracy"]["matched"] == c["new_poses"] and rep["accuracy"]["position_error_m"]["3d"]["rmse"] < 0.01
    assert np.isfinite(rep["vehicle_accuracy"]["position_error_m"]["3d"]["rmse"])
    assert rep["time_base"]["sim_time"] is True
    assert "Compared with" in printed
