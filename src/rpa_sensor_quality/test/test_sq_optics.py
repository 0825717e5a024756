"""Optics against hand computations, the thesis's Table 4.5 and an independent ray-casting reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, footprint, geometry, gsd, gsd_avg_grid, target_size

MAVIC = Camera(5472, 3648, 77.0, camera_id="dji_mavic_2_pro")


def test_table_4_5_mavic_2_pro_at_5_m_nadir():
    """Thesis Table 4.5: GSD_H 1.23 mm/px, GSD_V 1.34-1.35 mm/px."""
    g = gsd(MAVIC, 5.0)
    assert round(float(g.h_m) * 1e3, 2) == 1.23
    assert 1.335 <= float(g.v_m) * 1e3 <= 1.355


def test_fov_and_gsd_by_hand():
    # Eq 4.1: 5472 / 3648 = 1.5.  Eq 4.2: 2 atan(tan(38.5 deg) / 1.5).
    assert MAVIC.aspect == 1.5
    tan_half = 0.7954359  # tan(38.5 deg), from tables
    vfov = 2.0 * math.degrees(math.atan(tan_half / 1.5))
    assert MAVIC.vfov_deg == pytest.approx(vfov, rel=1e-6)
    assert MAVIC.vfov_deg == pytest.approx(55.873, abs=1e-3)
    # Eq 4.3 at R = 5 m: the angle per pixel is tiny, so 2 tan(a / 2N) R ~ (a / N) R.
    hfov_rad = 77.0 * math.pi / 180.0
    assert float(gsd(MAVIC, 5.0).h_m) == pytest.approx(hfov_rad / 5472 * 5.0, rel=1e-7)
    # Eq 4.4 at nadir: (VFOV / V_pix) R.
    assert float(gsd(MAVIC, 5.0).v_m) == pytest.approx(math.radians(vfov) / 3648 * 5.0, rel=1e-6)


def test_geometric_mean_not_sum():
    """Eq 4.6 is implemented as sqrt(H * V) (the thesis prints '+': dimensionally sqrt(metres))."""
    g = gsd(MAVIC, 5.0)
    assert float(g.avg_m) == pytest.approx(math.sqrt(1.2279820e-3 * 1.3365829e-3), rel=1e-6)
    assert float(g.h_m) < float(g.avg_m) < float(g.v_m)


def test_oblique_gsd_by_hand():
    # h = 10 m, GR = 10 m: R = 10 sqrt(2), theta = 45 deg, so GSD_V = kV R / cos 45 = 20 kV.
    g = gsd(MAVIC, 10.0, 10.0)
    assert float(g.geometry.slant_range_m) == pytest.approx(14.1421356, rel=1e-7)
    assert float(g.geometry.look_angle_deg) == pytest.approx(45.0)
    assert float(g.h_m) == pytest.approx(MAVIC.gsd_h_per_m * 14.1421356, rel=1e-7)
    assert float(g.v_m) == pytest.approx(MAVIC.gsd_v_per_m * 20.0, rel=1e-7)


def test_fixed_look_angle_uses_the_gimbal_angle():
    g = gsd(MAVIC, 10.0, 0.0, look_angle_deg=60.0)
    assert float(g.v_m) == pytest.approx(MAVIC.gsd_v_per_m * 10.0 * 2.0, rel=1e-9)  # 1 / cos 60 = 2
    assert float(g.h_m) == pytest.approx(MAVIC.gsd_h_per_m * 10.0, rel=1e-12)


def test_grid_hot_path_equals_the_plain_formulas():
    alt = np.array([2.0, 7.5, 40.0])
    gr = np.array([0.0, 3.0, 25.0, 90.0])
    for look in (None, 30.0):
        plain = gsd(MAVIC, alt[:, None], gr[None, :], look).avg_m
        np.testing.assert_allclose(gsd_avg_grid(MAVIC, alt, gr, look), plain, rtol=1e-12)


def test_camera_from_sensor_and_intrinsics():
    # Phantom 4 Pro: 13.2 mm wide sensor, 8.8 mm lens: HFOV = 2 atan(6.6 / 8.8) = 2 atan(0.75) = 73.74 deg.
    assert Camera.from_sensor(5472, 3648, 13.2, 8.8).hfov_deg == pytest.approx(73.7398, abs=1e-4)
    # fx = W / 2 gives HFOV 90 deg.
    assert Camera.from_intrinsics(1280, 720, 640.0).hfov_deg == pytest.approx(90.0)


def _ray_cast_footprint(cam: Camera, h: float, tilt_deg: float) -> np.ndarray:
    """Independent reference: rotate the four corner rays of the optical frame and cut the ground plane.

    World: x right (across), y forward (along), z up, aircraft at (0, 0, h). The camera optical
    frame (z forward, x right, y down) looks straight down at tilt 0 and pitches forward by tilt.
    """
    t = math.radians(tilt_deg)
    nadir = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # columns: cam x, y, z in world
    pitch = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)], [0.0, math.sin(t), math.cos(t)]])
    rot = pitch @ nadir  # pitches the optical axis (0, 0, -1) towards +y: (0, sin t, -cos t)
    np.testing.assert_allclose(rot @ [0.0, 0.0, 1.0], [0.0, math.sin(t), -math.cos(t)], atol=1e-15)
    tx, ty = math.tan(math.radians(cam.hfov_deg) / 2), math.tan(math.radians(cam.vfov_deg) / 2)
    corners = []
    for cx, cy in ((-tx, ty), (tx, ty), (tx, -ty), (-tx, -ty)):  # near-left, near-right, far-right, far-left
        d = rot @ np.array([cx, cy, 1.0])
        s = -h / d[2]
        corners.append([s * d[0], s * d[1]])
    return np.array(corners)


@pytest.mark.parametrize("tilt", [0.0, 10.0, 30.0, 45.0, 60.0])
def test_footprint_trapezoid_matches_ray_casting(tilt):
    fp = footprint(MAVIC, 20.0, tilt)
    ref = _ray_cast_footprint(MAVIC, 20.0, tilt)
    assert ref[2, 1] > ref[0, 1]  # the reference agrees which edge is far
    assert (ref[0, 1] > 0) == (tilt > MAVIC.vfov_deg / 2)  # the whole frame is ahead once tilted past VFOV/2
    np.testing.assert_allclose(np.array(fp.corners_m), ref, rtol=1e-9, atol=1e-9)
    # Shoelace area of the reference polygon.
    x, y = ref[:, 0], ref[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert fp.area_m2 == pytest.approx(area, rel=1e-9)


def test_nadir_footprint_is_the_rectangle():
    fp = footprint(MAVIC, 100.0)
    assert fp.near_width_m == pytest.approx(fp.far_width_m)
    assert fp.near_width_m == pytest.approx(2 * 100 * math.tan(math.radians(38.5)))
    assert fp.length_m == pytest.approx(2 * 100 * math.tan(math.radians(MAVIC.vfov_deg / 2)))
    assert fp.near_m == pytest.approx(-fp.far_m)


def test_footprint_beyond_the_horizon_is_unbounded():
    # VFOV/2 = 27.9 deg, so a 70 deg tilt puts the top edge above the horizon.
    fp = footprint(MAVIC, 10.0, 70.0)
    assert not fp.bounded and math.isinf(fp.area_m2)
    assert fp.near_m == pytest.approx(10.0 * math.tan(math.radians(70.0 - MAVIC.vfov_deg / 2)))


def test_target_size_from_bbox():
    # 100 x 50 px at nadir, 5 m: 100 GSD_H by 50 GSD_V.
    s = target_size(MAVIC, 100, 50, 5.0)
    g = gsd(MAVIC, 5.0)
    assert s.width_m == pytest.approx(100 * float(g.h_m))
    assert s.height_m == pytest.approx(50 * float(g.v_m))
    assert s.critical_dimension_m == pytest.approx(math.sqrt(s.width_m * s.height_m))
    # Least Sandpiper (78 x 31 mm) seen from 5 m would span ~63.5 x ~23.2 px.
    back = target_size(MAVIC, 0.078 / float(g.h_m), 0.031 / float(g.v_m), 5.0)
    assert (back.width_m, back.height_m) == pytest.approx((0.078, 0.031))


@pytest.mark.parametrize(("make", "match"), [
    (lambda: Camera(0, 3648, 77.0), "image width"),
    (lambda: Camera(5472, -1, 77.0), "image height"),
    (lambda: Camera(5472.5, 3648, 77.0), "whole number"),
    (lambda: Camera(5472, 3648, 180.0), r"hfov_deg must be in \(0, 180\)"),
    (lambda: Camera(5472, 3648, float("nan")), "finite"),
    (lambda: Camera.from_sensor(5472, 3648, -13.2, 8.8), "sensor_width_mm"),
    (lambda: Camera.from_sensor(5472, 3648, 13.2, float("inf")), "focal_length_mm"),
    (lambda: gsd(MAVIC, float("nan")), "altitude_m must be finite"),
    (lambda: gsd(MAVIC, 0.0), "altitude_m must be > 0"),
    (lambda: gsd(MAVIC, 10.0, -1.0), "ground_range_m must be >= 0"),
    (lambda: gsd(MAVIC, 10.0, 0.0, 90.0), r"look_angle_deg must be in \[0, 90\)"),
    (lambda: gsd(MAVIC, []), "altitude_m is empty"),
    (lambda: footprint(MAVIC, 10.0, -5.0), "tilt_deg"),
    (lambda: target_size(MAVIC, -3, 5, 10.0), "bbox_width_px"),
    (lambda: target_size(MAVIC, 6000, 5, 10.0), "larger than the image"),
    (lambda: geometry(np.array([1.0, np.inf])), "finite"),
])
def test_bad_inputs_raise_clear_errors(make, match):
    with pytest.raises(SensorQualityError, match=match):
        make()
