"""sim_flight --target charuco: the camera draws, the VPS looks for and the bridge aims at the same ChArUco pad
(no processes started)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rpa_camera.target import nested_pad
from rpa_sim import sim_flight


def test_plan_puts_the_charuco_pad_in_every_node(tmp_path: Path):
    args = sim_flight.build_parser().parse_args(["--target", "charuco", "--trajectory", "landing"])
    specs = {s.name: s for s in sim_flight.plan(args, tmp_path)}
    assert specs["camera"].params["target_type"] == "charuco"
    assert specs["vps_node"].params["target_type"] == "charuco"
    assert specs["camera"].params["sim_trajectory"] == "landing"
    pad = nested_pad()  # the defaults of the charuco_* parameters both nodes declare
    bridge = specs["mavlink_bridge"].params
    assert bridge["landing_target_aim_m"] == pytest.approx(list(pad.center))
    assert bridge["landing_target_size_m"] == pytest.approx([1.02, 1.02])
    chess = {s.name: s for s in sim_flight.plan(sim_flight.build_parser().parse_args([]), tmp_path)}
    assert chess["vps_node"].params["target_type"] == "chessboard"


def test_an_unknown_target_is_refused():
    with pytest.raises(SystemExit):
        sim_flight.build_parser().parse_args(["--target", "apriltag"])
