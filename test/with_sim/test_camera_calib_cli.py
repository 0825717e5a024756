"""``calibrate_camera``: outputs, exit codes and the bad-input matrix (one line, exit 2),
a video input, and live calibration from an image topic through a real rclpy graph."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rpa_camera.calibration.cli import main
from rpa_camera.calibration.report import read_intrinsics_std
from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.calibration_views import render_set, varied_view_set
from rpa_sim.render import Effects, SimCamera

BOARD = ChessboardTarget(9, 6, 0.03)
TRUTH = CameraModel.from_fov(640, 480, 70.0, D=(-0.25, 0.07, 0.001, -0.0008, -0.01), cx=322.5, cy=236.0)
ARGS = ["--pattern", "9x6", "--square-size-m", "0.03"]
PARSER_KEYS = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
               "distortion_coefficients", "rectification_matrix", "projection_matrix"]


@pytest.fixture(scope="module")
def renders():
    sim = SimCamera(TRUTH, BOARD, effects=Effects(noise_sigma_dn=1.5, blur_sigma_px=0.5, seed=3))
    return render_set(sim, varied_view_set(sim, 20, seed=1))


@pytest.fixture(scope="module")
def folder(renders, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("calib_set")
    for name, img, _ in renders:
        cv2.imwrite(str(d / f"{name}.png"), img)
    (d / "notes.txt").write_text("not an image, ignored\n")
    return d


def small_folder(tmp_path: Path, renders, n: int) -> Path:
    d = tmp_path / f"set{n}"
    d.mkdir()
    for name, img, _ in renders[:n]:
        cv2.imwrite(str(d / f"{name}.png"), img)
    return d


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("calibrate_camera: error: ") and "Traceback" not in err[0]
    return err[0]


# ---- outputs ------------------------------------------------------------------------------------
def test_folder_calibration_writes_yaml_report_and_pictures(folder, tmp_path, capsys):
    out = tmp_path / "out" / "cam.yaml"
    assert main([str(folder), *ARGS, "-o", str(out), "--camera-name", "sky_viper"]) == 0
    stdout = capsys.readouterr().out
    assert "[1/" not in stdout and "[20] view019.png: board" in stdout  # per-image progress
    assert "no warnings" in stdout

    text = out.read_text()
    assert text.startswith("# generated_by: calibrate_camera")
    assert "# board: chessboard 9x6 inner corners, square_size_m 0.03" in text
    doc = yaml.safe_load(text)
    assert list(doc) == PARSER_KEYS  # camera_calibration_parsers' keys, in its order
    assert doc["camera_name"] == "sky_viper" and doc["distortion_model"] == "plumb_bob"
    assert doc["distortion_coefficients"]["cols"] == 5 and doc["projection_matrix"]["cols"] == 4
    cam = CameraModel.load(out)
    assert abs(cam.fx / TRUTH.fx - 1) < 0.005 and abs(cam.cx - TRUTH.cx) < 2 and abs(cam.cy - TRUTH.cy) < 2

    rep = json.loads((tmp_path / "out" / "cam_report.json").read_text())
    assert rep["views_used"] == 20 and rep["frames"] == 20 and rep["warnings"] == []
    assert [v["name"] for v in rep["views"]] == [f"view{i:03d}.png" for i in range(20)]
    assert all(0 < v["error_px"] < 0.5 for v in rep["views"])
    assert rep["board"] == {"type": "chessboard", "inner_cols": 9, "inner_rows": 6, "square_size_m": 0.03}
    assert rep["coverage"]["good_enough"] and set(rep["coverage"]) >= {"X", "Y", "Size", "Skew", "image_corners"}
    assert rep["rms_px"] == pytest.approx(float(text.split("rms_reprojection_error_px: ")[1].split()[0]), abs=1e-4)
    # the intrinsics' 1-sigma (vps_node's calibration_report reads them): small, and honest about the real error
    std = rep["camera"]["std"]
    assert set(std) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert read_intrinsics_std(tmp_path / "out" / "cam_report.json") == (std["fx"], std["fy"], std["cx"], std["cy"])
    for k, true in (("fx", TRUTH.fx), ("fy", TRUTH.fy), ("cx", TRUTH.cx), ("cy", TRUTH.cy)):
        assert 0 < std[k] < 2.0, (k, std[k])
        assert abs(getattr(cam, k) - true) < 5 * std[k] + 0.05, (k, getattr(cam, k) - true, std[k])
    for key, size in (("coverage_png", None), ("errors_png", None), ("undistorted_png", (480, 640 * 2 + 8))):
        img = cv2.imread(rep["files"][key])
        assert img is not None, key
        if size:
            assert img.shape[:2] == size


def test_strict_exits_1_on_a_set_with_warnings(renders, tmp_path, capsys):
    d = small_folder(tmp_path, renders, 6)
    out = tmp_path / "few.yaml"
    assert main([str(d), *ARGS, "-o", str(out), "--strict", "-q", "--no-plots"]) == 1
    stdout = capsys.readouterr().out
    assert "warning: [few_views]" in stdout
    assert out.is_file() and (tmp_path / "few_report.json").is_file()
    assert not (tmp_path / "few_coverage.png").exists()
    assert main([str(d), *ARGS, "-o", str(out), "-q", "--no-plots"]) == 0  # warnings alone do not fail


def test_video_keeps_only_frames_that_add_coverage(renders, tmp_path, capsys):
    video = tmp_path / "calib.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    assert w.isOpened()
    blank = np.full((480, 640, 3), 128, np.uint8)
    for _, img, _ in renders[:12]:
        for _ in range(3):  # the board held still for three frames
            w.write(img)
        w.write(blank)  # and a frame without it
    w.release()
    out = tmp_path / "video.yaml"
    assert main([str(video), *ARGS, "-o", str(out), "--no-plots"]) == 0
    stdout = capsys.readouterr().out
    assert "kept view 1:" in stdout and "X [" in stdout
    rep = json.loads((tmp_path / "video_report.json").read_text())
    assert rep["frames"] == 48 and rep["boards_found"] == 36
    assert 6 <= rep["views_used"] <= 12  # at most one per pose
    assert rep["detector"]["fast_check"] is True  # the default for a stream
    names = [v["name"] for v in rep["views"]]
    assert len(set(names)) == len(names) and all(n.startswith("frame_") for n in names)


# ---- bad input: one line, exit 2 -----------------------------------------------------------------
def test_empty_and_missing_folders(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), *ARGS]) == 2
    assert "no images" in one_error_line(capsys)
    assert main([str(tmp_path / "nope"), *ARGS]) == 2
    assert "no such folder or video" in one_error_line(capsys)


def test_unreadable_image_is_skipped_and_named(renders, tmp_path, capsys):
    d = small_folder(tmp_path, renders, 4)
    (d / "broken.png").write_bytes(b"\x89PNG but not really")
    assert main([str(d), *ARGS, "-q", "--no-plots", "-o", str(tmp_path / "cam.yaml")]) == 0
    cap = capsys.readouterr()
    assert "skipped broken.png: cannot decode image" in cap.err and "Traceback" not in cap.err
    assert "calibrated 640x480 pinhole: 4 views" in cap.out


def test_mixed_image_sizes(renders, tmp_path, capsys):
    d = small_folder(tmp_path, renders, 4)
    cv2.imwrite(str(d / "view999.png"), cv2.resize(renders[0][1], (320, 240)))
    assert main([str(d), *ARGS]) == 2
    line = one_error_line(capsys)
    assert "mixed image sizes" in line and "320x240" in line and "640x480" in line


def test_no_board_in_any_image(tmp_path, capsys):
    d = tmp_path / "blank"
    d.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(d / f"b{i}.png"), rng.integers(0, 255, (480, 640), dtype=np.uint8))
    assert main([str(d), *ARGS]) == 2
    assert "no 9x6 chessboard (inner corners) found in any of the 3 frame(s)" in one_error_line(capsys)


def test_wrong_pattern_size_names_the_board_it_sees(renders, tmp_path, capsys):
    d = small_folder(tmp_path, renders, 4)
    assert main([str(d), "--pattern", "10x7", "--square-size-m", "0.03"]) == 2  # squares, not inner corners
    line = one_error_line(capsys)
    assert "no 10x7 chessboard" in line and "a 9x6 board is visible" in line and "--pattern 9x6" in line


def test_too_few_views_with_the_board(renders, tmp_path, capsys):
    d = small_folder(tmp_path, renders, 2)
    assert main([str(d), *ARGS]) == 2
    assert "only 2 view(s) with the board" in one_error_line(capsys)


@pytest.mark.parametrize(("args", "expect"), [
    (["--pattern", "9by6", "--square-size-m", "0.03"], "--pattern must be COLSxROWS"),
    (["--pattern", "2x6", "--square-size-m", "0.03"], "at least 3x3"),
    (["--pattern", "9x6", "--square-size-m", "0"], "--square-size-m must be > 0"),
    (["--pattern", "9x6", "--square-size-m", "25"], "is in metres"),
    (["--pattern", "9x6"], "the following arguments are required: --square-size-m"),
    (["--pattern", "9x6", "--square-size-m", "0.03", "--model", "kannala"], "invalid choice"),
    (["--pattern", "9x6", "--square-size-m", "0.03", "--alpha", "2"], "alpha must be in [0, 1]"),
])
def test_bad_options(folder, args, expect, capsys):
    assert main([str(folder), *args]) == 2
    assert expect in one_error_line(capsys)


def test_ros_args_only_in_live_mode(folder, capsys):
    assert main([str(folder), *ARGS, "--ros-args", "-r", "__ns:=/uav1"]) == 2
    assert "--ros-args is only for live mode" in one_error_line(capsys)


def test_bad_sources(tmp_path, folder, capsys):
    text = tmp_path / "list.txt"
    text.write_text("left01.jpg\n")
    assert main([str(text), *ARGS]) == 2
    assert "not a known video type" in one_error_line(capsys)
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"RIFF....AVI garbage" * 10)
    assert main([str(junk), *ARGS]) == 2
    assert "video" in one_error_line(capsys)
    assert main([*ARGS]) == 2
    assert "give exactly one input" in one_error_line(capsys)
    assert main([str(folder), "--topic", "image_raw", *ARGS]) == 2
    assert "give exactly one input" in one_error_line(capsys)


# ---- the installed executable ----------------------------------------------------------------------
def test_installed_executable_runs_and_fails_cleanly(folder, tmp_path):
    from rpa_common.testing import resolve

    exe = resolve("rpa_camera", "calibrate_camera")
    ok = subprocess.run([exe, str(folder), *ARGS, "-o", str(tmp_path / "c.yaml"), "-q"], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "calibrated 640x480 pinhole: 20 views" in ok.stdout
    assert CameraModel.load(tmp_path / "c.yaml").width == 640
    bad = subprocess.run([exe, str(tmp_path / "missing"), *ARGS], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    missing = tmp_path / "missing"
    assert bad.stderr.strip().splitlines() == [f"calibrate_camera: error: no such folder or video: {missing}"]


@pytest.mark.ros
def test_live_topic_calibration(renders, tmp_path):
    """The executable as a node: frames published on a topic, views kept as they add coverage,
    calibrated once --max-views are stored."""
    from rpa_common.qos import SENSOR_QOS
    from rpa_common.testing import resolve, ros_context
    from sensor_msgs.msg import Image

    from rpa_camera.image_codec import to_msg

    out = tmp_path / "live.yaml"
    exe = resolve("rpa_camera", "calibrate_camera")
    proc = subprocess.Popen([exe, "--topic", "calib/image", *ARGS, "-o", str(out), "--max-views", "10",
                             "--timeout-s", "90", "--no-plots", "--ros-args", "-r", "__ns:=/uav1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with ros_context("calib_publisher") as node:
            pub = node.create_publisher(Image, "/uav1/calib/image", SENSOR_QOS)
            i = 0
            deadline = time.monotonic() + 100
            while proc.poll() is None and time.monotonic() < deadline:
                _, img, _ = renders[i % len(renders)]
                pub.publish(to_msg(img, "bgr8", node.get_clock().now().to_msg(), "camera_optical_frame"))
                i += 1
                time.sleep(0.05)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, output
    assert "listening on /uav1/calib/image" in output and "kept view 10:" in output  # the namespace applies
    rep = json.loads((tmp_path / "live_report.json").read_text())
    assert rep["views_used"] + len(rep["views_rejected"]) == 10
    cam = CameraModel.load(out)
    assert abs(cam.fx / TRUTH.fx - 1) < 0.02  # 10 views kept by coverage, not chosen by hand
