"""The sensor_quality CLI: exit codes, one-line errors, tables, JSON and the plot."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from rpa_sensor_quality.cli import main
from rpa_sensor_quality.criteria import TARGETS, get_criteria
from rpa_sensor_quality.optics import Camera, gsd

MAVIC = ["--camera", "dji_mavic_2_pro"]
BIRD = ["--target", "least_sandpiper"]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_gsd_json_matches_the_library(capsys):
    out = _json(capsys, ["gsd", *MAVIC, *BIRD, "--altitude-m", "5", "20", "--ground-range-m", "3", "--json"])
    cam = Camera(5472, 3648, 77.0)
    for row, h in zip(out, (5.0, 20.0), strict=True):
        g = gsd(cam, h, 3.0)
        assert row["gsd_h_m"] == pytest.approx(float(g.h_m))
        assert row["gsd_v_m"] == pytest.approx(float(g.v_m))
        p = get_criteria().probability("identification", g.avg_m, TARGETS["least_sandpiper"].critical_dimension_m)
        assert row["tasks"][2] == {"task": "identification", "threshold": 6.0, "probability": pytest.approx(float(p))}


def test_gsd_table_shows_table_4_5(capsys):
    assert main(["gsd", *MAVIC, "--altitude-m", "5"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("5 ") or line.strip().startswith("5 "))
    assert "1.228" in row and "1.337" in row
    assert "rectangle" in out


def test_envelope_json_and_plot(tmp_path, capsys):
    png = tmp_path / "env.png"
    out = _json(capsys, ["envelope", *MAVIC, *BIRD, "--altitude-m", "1:60:30", "--ground-range-m", "0:40:20",
                         "--required-probability", "0.7", "--plot", str(png), "--json"])
    assert out["required_probability"] == 0.7
    ident = next(t for t in out["tasks"] if t["task"] == "identification")
    assert ident["max_altitude_m"] < out["tasks"][0]["max_altitude_m"]
    assert ident["footprint_at_max_altitude"]["near_width_m"] == pytest.approx(
        2 * ident["max_altitude_m"] * math.tan(math.radians(38.5)))
    assert np.array(out["probability"]["detection"]).shape == (30, 20)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 2 * height  # three panels side by side


def test_envelope_table_reports_max_altitude_and_footprint(capsys):
    assert main(["envelope", *MAVIC, "--target-m", "0.078", "0.031", "--tasks", "identification",
                 "--altitude-m", "1:40:40", "--ground-range-m", "0:20:21", "--grid-rows", "0"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("identification"))
    assert "15.99" in line  # d_c / 12 / k, see test_sq_envelope
    assert "25.44 x 16.96" in line  # 2 h tan(38.5 deg) x 2 h tan(27.94 deg) at h = 15.99 m


def test_size_and_cameras(capsys):
    out = _json(capsys, ["size", "--camera", "rpi_camera_v1_3", "--altitude-m", "10", "--bbox-px", "40", "30",
                         "--json"])
    assert out["width_m"] == pytest.approx(40 * out["gsd_h_m"])
    cams = _json(capsys, ["cameras", "--json"])
    assert "sky_viper_journey" in {c["camera_id"] for c in cams["cameras"]}


@pytest.mark.parametrize(("argv", "match"), [
    (["gsd", *MAVIC, "--altitude-m", "nan"], "altitude_m must be finite"),
    (["gsd", *MAVIC, "--altitude-m", "10", "--look-angle-deg", "90"], "look_angle_deg"),
    (["gsd", "--camera", "nope", "--altitude-m", "10"], "unknown camera 'nope'"),
    (["gsd", "--width-px", "0", "--height-px", "10", "--hfov-deg", "60", "--altitude-m", "1"], "both the image"),
    (["gsd", "--width-px", "100", "--height-px", "10", "--hfov-deg", "180", "--altitude-m", "1"], "hfov_deg"),
    (["gsd", *MAVIC, "--altitude-m", "10", "--tasks", "detection"], "need a target"),
    (["envelope", *MAVIC], "needs a target"),
    (["envelope", *MAVIC, *BIRD, "--altitude-m", "1:10:0"], "empty grid"),
    (["envelope", *MAVIC, *BIRD, "--altitude-m", "1:10"], "MIN:MAX:STEPS"),
    (["envelope", *MAVIC, *BIRD, "--required-probability", "1"], "required_probability"),
    (["envelope", *MAVIC, "--target-m", "-1", "0.1"], "target height_m must be > 0"),
    (["envelope", *MAVIC, *BIRD, "--plot", "/nonexistent/dir/x.png"], "plot folder does not exist"),
    (["size", *MAVIC, "--altitude-m", "10", "--bbox-px", "-4", "3"], "bbox_width_px"),
    (["cameras", "--db", "/nonexistent.yaml"], "camera database not found"),
])
def test_user_errors_are_one_line_exit_2(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sensor_quality: error: ") and match in err
    assert len(err.splitlines()) == 1


def test_installed_executable_exit_codes():
    exe = shutil.which("sensor_quality")
    if exe is None:
        from rpa_common.testing import resolve

        exe = resolve("rpa_sensor_quality", "sensor_quality")
    ok = subprocess.run([exe, "gsd", *MAVIC, "--altitude-m", "5"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "1.228" in ok.stdout
    bad = subprocess.run([exe, "gsd", *MAVIC, "--altitude-m", "-5"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    usage = subprocess.run([exe, "bogus"], capture_output=True, text=True, timeout=60)
    assert usage.returncode == 2 and "usage" in usage.stderr
