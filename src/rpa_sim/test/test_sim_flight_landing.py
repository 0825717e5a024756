"""sim_flight's precision-landing and attitude wiring, report lines, and what its recorder records (no processes
started)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rpa_sim import sim_flight


def test_a_landing_flies_the_charuco_pad_by_default_for_the_whole_flight(tmp_path: Path):
    args = sim_flight.build_parser().parse_args(["--trajectory", "landing", "--duration", "23"])
    specs = {s.name: s for s in sim_flight.plan(args, tmp_path)}
    assert specs["camera"].params["target_type"] == specs["vps_node"].params["target_type"] == "charuco"
    assert specs["camera"].params["sim_period_s"] == 23.0  # the descent reaches 0.15 m at the flight's end
    # the nested pad: 8 x 8 squares of 12 cm with a 3 cm border; its 7 x 7 inner corners start one square in
    bridge = specs["mavlink_bridge"].params
    assert bridge["landing_target_aim_m"] == pytest.approx([0.36, 0.36, 0.0])
    assert bridge["landing_target_size_m"] == pytest.approx([1.02, 1.02])
    hover = sim_flight.plan(sim_flight.build_parser().parse_args([]), tmp_path)
    assert {s.name: s for s in hover}["camera"].params["target_type"] == "chessboard"
    assert "sim_period_s" not in {s.name: s for s in hover}["camera"].params


def test_plan_turns_the_landing_target_on_for_the_pad_centre_and_gives_the_autopilot_the_truth(tmp_path: Path):
    args = sim_flight.build_parser().parse_args(["--trajectory", "landing", "--target", "chessboard",
                                                 "--attitude-noise-deg", "0.3"])
    specs = {s.name: s for s in sim_flight.plan(args, tmp_path)}
    bridge, ap = specs["mavlink_bridge"].params, specs["sim_autopilot"]
    # the 9 x 6 board of 40 mm squares: centre of its inner-corner grid, printed size with one-square border
    assert bridge["landing_target"] is True
    assert bridge["landing_target_aim_m"] == pytest.approx([0.16, 0.10, 0.0])
    assert bridge["landing_target_size_m"] == pytest.approx([0.48, 0.36])
    a = list(ap.args)
    assert "--ground-truth" in a and a[a.index("--aim-m") + 1:a.index("--aim-m") + 4] == ["0.16", "0.1", "0.0"]
    assert a[a.index("--attitude-noise-deg") + 1] == "0.3"
    assert ap.params == {"use_sim_time": True}  # its boot clock and truth on the flight's clock


def test_report_lines_name_the_figures(capsys):
    sim_flight._report_landing({
        "landing_targets": 12, "angle_error_median_deg": 0.0123, "angle_error_p95_deg": 0.05,
        "angle_error_max_deg": 0.1, "last_target": {"distance_m": 0.74, "offset_error_m": 0.0021},
        "trajectory_end": {"height_m": 0.15, "offset_m": [0.03, -0.04], "offset_norm_m": 0.05,
                      "last_target_before_s": 1.5}})
    sim_flight._report_attitude({"attitude_sent": 100, "latency_ms": 10.0, "noise_deg": 0.5, "imu_matched": 90,
                                 "stamp_error_median_ms": -0.3, "stamp_error_p95_abs_ms": 2.1})
    sim_flight._report_landing({"landing_targets": 0})
    out = capsys.readouterr().out.splitlines()
    assert "angle error vs truth median 0.0123 deg, p95 0.0500 deg" in out[0]
    assert "0.74 m from the pad, its offset off by 0.21 cm" in out[0]
    assert ("the scripted trajectory ended 0.15 m above the pad, 5.0 cm off its centre (forward 3.0, right -4.0 cm; "
            "the trajectory's own, not measured)") in out[0]
    assert "touchdown" not in out[0]  # nothing in the line claims a measured landing
    assert "no LANDING_TARGET for the last 1.50 s" in out[0]
    assert "median -0.30 ms, p95 |error| 2.10 ms" in out[1]
    assert out[2] == "sim_flight: landing target: no LANDING_TARGET judged"


def test_verbose_report_gives_the_vps_latency_per_detector_path(capsys):
    sim_flight._report_latency_by_path({
        "roi": {"frames": 90, "latency_median_ms": 7.04, "latency_p95_ms": 12.46},
        "no pose": {"frames": 3, "latency_median_ms": 1.0, "latency_p95_ms": 1.2},
        "guided": {"frames": 10, "latency_median_ms": 30.0, "latency_p95_ms": 47.51}})
    sim_flight._report_latency_by_path({})
    out = capsys.readouterr().out.splitlines()
    assert out[0] == ("sim_flight: VPS latency by detector path: roi 90 frames, p50 7.0 / p95 12.5 ms; "
                      "guided 10 frames, p50 30.0 / p95 47.5 ms; no pose 3 frames, p50 1.0 / p95 1.2 ms")
    assert out[1] == "sim_flight: VPS latency by detector path: no frames"


def test_no_bag_images_records_no_image_topic(tmp_path: Path) -> None:
    def topics(*argv: str) -> list[str]:
        specs = {s.name: s for s in sim_flight.plan(sim_flight.build_parser().parse_args(list(argv)), tmp_path)}
        return specs["recorder"].params["topics"]

    assert "camera/image_raw/compressed" in topics("--bag", str(tmp_path / "b"))
    assert "camera/image_raw/compressed" not in topics("--bag", str(tmp_path / "b"), "--no-bag-images")
    assert "camera/image_raw/compressed" not in topics()  # a bag in a temp folder, not kept: no JPEG cost
    assert "camera/camera_info" in topics() and "camera/camera_info" in topics("--no-bag-images")
