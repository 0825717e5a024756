"""The shipped camera database, a user's extension of it, and camera_info YAML parsing."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest
import yaml

from rpa_sensor_quality.camera_db import builtin_database_path, load_camera_info, load_database, resolve_camera
from rpa_sensor_quality.errors import SensorQualityError


def test_shipped_cameras():
    db = load_database()
    assert {"dji_mavic_2_pro", "rpi_camera_v1_3", "sky_viper_journey"} <= set(db.cameras)
    mavic = db.get("dji_mavic_2_pro")
    assert (mavic.width_px, mavic.height_px, mavic.hfov_deg) == (5472, 3648, 77.0)
    rpi = db.get("rpi_camera_v1_3")
    assert (rpi.width_px, rpi.height_px) == (2592, 1944)
    # The vendor's vertical FOV (41.41 +/- 0.11 deg) follows from its horizontal one through Eq 4.2.
    assert rpi.vfov_deg == pytest.approx(41.41, abs=0.11)
    for cam in db.cameras.values():
        assert cam.source, f"{cam.camera_id} cites no source"


def test_sky_viper_fov_comes_from_its_calibration_file():
    db = load_database()
    cam = db.get("sky_viper_journey")
    calib = yaml.safe_load((builtin_database_path().parent / "sky_viper_journey_camera_info.yaml").read_text())
    fx = calib["camera_matrix"]["data"][0]
    assert (cam.width_px, cam.height_px) == (1280, 720) == (calib["image_width"], calib["image_height"])
    assert cam.hfov_deg == pytest.approx(math.degrees(2 * math.atan(1280 / (2 * fx))))


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


CAMERA_INFO = """\
    image_width: 640
    image_height: 480
    camera_name: left
    camera_matrix:
      rows: 3
      cols: 3
      data: [320.0, 0.0, 319.5, 0.0, 320.0, 239.5, 0.0, 0.0, 1.0]
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
    """


def test_user_file_adds_and_overrides(tmp_path):
    _write(tmp_path, "mine_info.yaml", CAMERA_INFO)
    user = _write(tmp_path, "cams.yaml", """\
        cameras:
          dji_mavic_2_pro:
            image_width_px: 5472
            image_height_px: 3648
            sensor_width_mm: 13.2
            focal_length_mm: 10.26
          mine:
            camera_info: mine_info.yaml
        """)
    db = load_database(user)
    assert db.files[-1] == user
    # 2 atan(6.6 / 10.26) = 65.51 deg replaces the shipped 77 deg.
    assert db.get("dji_mavic_2_pro").hfov_deg == pytest.approx(65.51, abs=0.01)
    assert db.get("mine").hfov_deg == pytest.approx(90.0)  # fx = W / 2
    assert "rpi_camera_v1_3" in db


@pytest.mark.parametrize(("body", "match"), [
    ("cameras:\n  x:\n    image_width_px: 10\n    image_height_px: 10\n", "exactly one of"),
    ("cameras:\n  x:\n    image_width_px: 10\n    image_height_px: 10\n    hfov_deg: 50\n    camera_info: a.yaml\n",
     "exactly one of"),
    ("cameras:\n  x:\n    image_width_px: 10\n    image_height_px: 10\n    hfov_deg: 200\n", "hfov_deg"),
    ("cameras:\n  x:\n    image_width_px: 0\n    image_height_px: 10\n    hfov_deg: 50\n", "image width"),
    ("cameras:\n  x:\n    image_height_px: 10\n    hfov_deg: 50\n", "missing image_width_px"),
    ("cameras:\n  x:\n    image_width_px: 10\n    image_height_px: 10\n    hfov: 50\n", "unknown field"),
    ("cameras:\n  Bad-Id:\n    image_width_px: 10\n    image_height_px: 10\n    hfov_deg: 50\n", "ids are lower"),
    ("cameras:\n  x:\n    image_width_px: 10\n    image_height_px: 10\n    sensor_width_mm: 5\n", "go together"),
    ("cameras:\n  x:\n    camera_info: missing.yaml\n", "camera_info file not found"),
    ("cameras: [1, 2]\n", "top-level 'cameras:' mapping"),
    ("cams: {}\n", "top-level 'cameras:' mapping"),
    ("cameras: {x: [unclosed\n", "not valid YAML"),
])
def test_bad_user_files(tmp_path, body, match):
    with pytest.raises(SensorQualityError, match=match):
        load_database(_write(tmp_path, "cams.yaml", body))


def test_missing_user_file_is_a_clear_error(tmp_path):
    with pytest.raises(SensorQualityError, match="camera database not found"):
        load_database(tmp_path / "nope.yaml")


@pytest.mark.parametrize(("text", "match"), [
    ("image_width: 640\nimage_height: 480\n", "missing camera_matrix"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n", "9 numbers"),
    ("image_width: 640\nimage_height: 480\ncamera_matrix: {data: [0, 0, 0, 0, 0, 0, 0, 0, 1]}\n", "fx"),
    ("image_width: -640\nimage_height: 480\ncamera_matrix: {data: [500, 0, 0, 0, 500, 0, 0, 0, 1]}\n",
     "image size must be positive"),
    ("- a\n- b\n", "not a camera_info mapping"),
])
def test_bad_camera_info(tmp_path, text, match):
    with pytest.raises(SensorQualityError, match=match):
        load_camera_info(_write(tmp_path, "ci.yaml", text))


def test_camera_info_hfov(tmp_path):
    cam = load_camera_info(_write(tmp_path, "ci.yaml", CAMERA_INFO))
    assert (cam.width_px, cam.height_px, cam.name) == (640, 480, "left")
    assert cam.hfov_deg == pytest.approx(90.0)


def test_resolve_camera_rules():
    db = load_database()
    assert resolve_camera(db, "rpi_camera_v1_3").camera_id == "rpi_camera_v1_3"
    assert resolve_camera(db, "", 1000, 500, 60.0).hfov_deg == 60.0
    assert resolve_camera(db, "", 1000, 500, 0.0, 6.0, 3.0).hfov_deg == pytest.approx(90.0)
    for args, match in [(("nope",), "unknown camera 'nope'"), (("rpi_camera_v1_3", 100), "not both"),
                        (("",), "no camera"), (("", 1000, 0, 60.0), "both the image width and height"),
                        (("", 1000, 500, 60.0, 6.0, 3.0), "not both"), (("", 1000, 500, 0.0, 6.0), "both"),
                        (("", 1000, 500, float("nan")), "finite")]:
        with pytest.raises(SensorQualityError, match=match):
            resolve_camera(db, *args)
