"""CameraModel and its camera_info YAML (the camera_calibration_parsers format)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rpa_common.errors import UserError
from sensor_msgs.msg import CameraInfo

from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CameraInfoError

# What camera_calibration_parsers' writeCalibrationYml emits (yaml-cpp: block map, flow
# sequences, integers without a decimal point, doubles in exponent form where shorter).
PARSERS_YAML = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [532.7950196012199, 0, 342.4584466085751, 0, 532.9183668055182, 233.9011074926707, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.2808739903890537, 0.02593198633730958, 0.001216566898312751, -1.35593486670656e-05, 0.1626]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [532.7950196012199, 0, 342.4584466085751, 0, 0, 532.9183668055182, 233.9011074926707, 0, 0, 0, 1, 0]
"""

# What the camera_calibration GUI (cameracalibrator, ost.yaml) writes: padded, multi-line data.
OST_YAML = """\
image_width: 1280
image_height: 720
camera_name: sky_viper
camera_matrix:
  rows: 3
  cols: 3
  data: [ 912.31005,    0.     ,  641.22873,
            0.     ,  911.88462,  355.10761,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.251934, 0.081723, 0.000413, -0.000962, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 851.2998 ,    0.     ,  640.7707 ,    0.     ,
            0.     ,  870.96338,  354.56183,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
"""

KEY_ORDER = ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
             "distortion_coefficients", "rectification_matrix", "projection_matrix"]


def _model() -> CameraModel:
    K = np.array([[912.3100512345678, 0.25, 641.2287], [0, 911.8846234, 355.10761], [0, 0, 1]])
    D = np.array([-0.2519340001, 0.0817234, 4.13e-4, -9.62e-7, 1e-12])
    R = np.array([[0.9998, -0.0199986, 0.0], [0.0199986, 0.9998, 0.0], [0, 0, 1]])
    P = np.array([[851.2998, 0, 640.7707, -45.5], [0, 870.96338, 354.56183, 0], [0, 0, 1, 0]])
    return CameraModel(1280, 720, K, D, "plumb_bob", "sky_viper", R, P)


def test_yaml_round_trip_is_exact(tmp_path: Path) -> None:
    m = _model()
    path = m.save(tmp_path / "sub" / "cam.yaml", comments={"rms_px": 0.21, "board": "9x6 25 mm"})
    back = CameraModel.load(path)
    assert (back.width, back.height, back.camera_name, back.distortion_model) == (1280, 720, "sky_viper", "plumb_bob")
    for name in ("K", "D", "R", "P"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))  # bit-exact, not approximate
    assert path.read_text().startswith("# rms_px: 0.21\n# board: 9x6 25 mm\n")


def test_written_yaml_has_the_parsers_layout() -> None:
    text = _model().dumps()
    d = yaml.safe_load(text)
    assert list(d) == KEY_ORDER
    for key, (rows, cols) in {"camera_matrix": (3, 3), "distortion_coefficients": (1, 5),
                              "rectification_matrix": (3, 3), "projection_matrix": (3, 4)}.items():
        assert (d[key]["rows"], d[key]["cols"]) == (rows, cols)
        assert len(d[key]["data"]) == rows * cols
        # every entry must read back as a number (YAML 1.1 takes "1e-12" for a string)
        assert all(isinstance(v, (int, float)) for v in d[key]["data"]), d[key]["data"]
    assert "  data: [" in text  # flow sequences, as yaml-cpp emits them


def test_reads_what_camera_calibration_parsers_writes(tmp_path: Path) -> None:
    p = tmp_path / "left.yaml"
    p.write_text(PARSERS_YAML)
    m = CameraModel.load(p)
    assert (m.width, m.height, m.camera_name) == (640, 480, "narrow_stereo/left")
    assert m.fx == 532.7950196012199 and m.cy == 233.9011074926707
    assert m.D.tolist() == [-0.2808739903890537, 0.02593198633730958, 0.001216566898312751,
                            -1.35593486670656e-05, 0.1626]
    np.testing.assert_array_equal(m.R, np.eye(3))
    assert m.P[0, 2] == 342.4584466085751 and m.P[2, 2] == 1.0
    # and writing it again gives the same numbers
    again = yaml.safe_load(m.dumps())
    assert again["distortion_coefficients"]["data"] == m.D.tolist()
    assert again["camera_matrix"]["data"] == m.K.reshape(-1).tolist()


def test_reads_the_calibrator_ost_yaml() -> None:
    m = CameraModel.loads(OST_YAML)
    assert (m.width, m.height) == (1280, 720)
    np.testing.assert_allclose(m.K, [[912.31005, 0, 641.22873], [0, 911.88462, 355.10761], [0, 0, 1]])
    assert m.P[0, 0] == 851.2998 and m.D[0] == -0.251934


def test_reads_rational_polynomial_and_equidistant() -> None:
    d = yaml.safe_load(PARSERS_YAML)
    d["distortion_model"] = "rational_polynomial"
    d["distortion_coefficients"] = {"rows": 1, "cols": 8, "data": [0.1, -0.2, 0.001, 0.002, 0.01, 0.3, -0.1, 0.02]}
    assert CameraModel.from_dict(d).D.size == 8
    d["distortion_model"] = "equidistant"
    d["distortion_coefficients"] = {"rows": 1, "cols": 4, "data": [0.1, -0.02, 0.003, -0.0004]}
    assert CameraModel.from_dict(d).is_fisheye


def test_optional_matrices_default_like_the_parsers() -> None:
    text = "\n".join(line for line in PARSERS_YAML.splitlines()[:7])  # size, name, K only
    m = CameraModel.loads(text)
    np.testing.assert_array_equal(m.R, np.eye(3))
    np.testing.assert_array_equal(m.P, np.hstack([m.K, np.zeros((3, 1))]))
    assert m.distortion_model == "plumb_bob" and not m.D.any()


# ---- bad files -----------------------------------------------------------------------------------
def _bad(text: str, tmp_path: Path) -> str:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(CameraInfoError) as info:
        CameraModel.load(p)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_missing_file() -> None:
    with pytest.raises(CameraInfoError, match=r"camera_info file not found: /nonexistent/cam\.yaml"):
        CameraModel.load("/nonexistent/cam.yaml")


def test_directory_instead_of_file(tmp_path: Path) -> None:
    with pytest.raises(CameraInfoError, match="cannot read camera_info file"):
        CameraModel.load(tmp_path)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda t: t.replace("camera_matrix:\n  rows: 3\n  cols: 3\n  data: [532.7950196012199, 0, 342.4584466085751, "
                         "0, 532.9183668055182, 233.9011074926707, 0, 0, 1]\n", ""), "missing camera_matrix"),
    (lambda t: t.replace("image_width: 640\n", ""), "missing image_width"),
    (lambda t: t.replace("data: [1, 0, 0, 0, 1, 0, 0, 0, 1]", "data: [1, 0, 0, 0, 1, 0]"),
     "rectification_matrix needs 9 numbers, got 6"),
    (lambda t: t.replace("0.1626]", "x]"), "distortion_coefficients data is not a list of numbers"),
    (lambda t: t.replace("233.9011074926707, 0, 0, 1]", "233.9011074926707, 0, 0, 2]"), "not a valid pinhole K"),
    (lambda t: t.replace("distortion_model: plumb_bob", "distortion_model: fisheye62"),
     "unknown distortion model 'fisheye62'"),
    (lambda t: t.replace("0.1626]", ".nan]"), "NaN"),
    (lambda t: t.replace("image_width: 640", "image_width: wide"), "must be integers"),
    (lambda t: t.replace("image_width: 640", "image_width: 0"), "must be positive"),
    (lambda t: t.replace("0.001216566898312751, -1.35593486670656e-05, 0.1626", "0"),
     "plumb_bob distortion needs 5 coefficients (k1 k2 p1 p2 k3), got 3"),
    (lambda t: "camera_matrix: [1, 2\n", "not valid YAML"),
    (lambda t: "- 1\n- 2\n", "not a camera_info mapping"),
    (lambda t: "", "not a camera_info mapping"),
])
def test_bad_yaml_is_refused_with_one_line(edit: object, match: str, tmp_path: Path) -> None:
    assert match in _bad(edit(PARSERS_YAML), tmp_path)  # type: ignore[operator]


def test_camera_info_error_is_a_user_error() -> None:
    assert issubclass(CameraInfoError, UserError)


# ---- CameraInfo messages, scaling, FOV ------------------------------------------------------------
def test_camera_info_message_round_trip() -> None:
    m = _model()
    msg = m.fill_msg(CameraInfo())
    assert (msg.width, msg.height, msg.distortion_model) == (1280, 720, "plumb_bob")
    np.testing.assert_array_equal(np.asarray(msg.k).reshape(3, 3), m.K)
    np.testing.assert_array_equal(np.asarray(msg.p).reshape(3, 4), m.P)
    back = CameraModel.from_msg(msg, "sky_viper")
    for name in ("K", "D", "R", "P"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))


def test_uncalibrated_camera_info_is_refused() -> None:
    msg = CameraInfo()
    msg.width, msg.height = 640, 480
    with pytest.raises(CameraInfoError, match="no camera matrix"):
        CameraModel.from_msg(msg)


def test_scaled_model_projects_to_the_resized_pixels() -> None:
    m = _model()
    half = m.scaled(640, 360)
    pts = np.array([[0.1, -0.2, 2.0], [-0.5, 0.3, 1.5], [0.0, 0.0, 3.0]])
    # A pixel centre u maps to (u + 0.5) * s - 0.5 when an image is resized by s.
    np.testing.assert_allclose(half.project(pts), (m.project(pts) + 0.5) * 0.5 - 0.5, atol=1e-9)
    assert half.P[0, 3] == pytest.approx(m.P[0, 3] * 0.5)
    assert half.P[0, 2] == pytest.approx((m.P[0, 2] + 0.5) * 0.5 - 0.5)
    assert half.hfov_deg == pytest.approx(m.hfov_deg, abs=0.05)


def test_from_fov() -> None:
    m = CameraModel.from_fov(1280, 720, 90.0)
    assert m.fx == pytest.approx(640.0)
    assert m.hfov_deg == pytest.approx(90.0)
    assert m.vfov_deg == pytest.approx(math.degrees(2 * math.atan(360 / 640)))
    with pytest.raises(CameraInfoError):
        CameraModel.from_fov(1280, 720, 180.0)


def test_project_and_undistort_are_inverse() -> None:
    m = _model()
    pts = np.array([[0.3, -0.2, 1.0], [-0.4, 0.25, 1.0], [0.05, 0.1, 1.0]])
    uv = m.project(pts)
    np.testing.assert_allclose(m.undistort_points(uv), pts[:, :2], atol=1e-9)
