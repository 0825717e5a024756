"""The coverage metrics (against hand computations) and the thesis-derived checks: each
warning is triggered by a rendered set built to trigger it, and a good set is silent
(test_vps_calib_synthetic.py::test_a_good_set_draws_no_warning)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_camera.calibration.checks import CheckThresholds, check_calibration
from rpa_camera.calibration.coverage import (
    SampleSelector,
    ViewParams,
    corner_coverage,
    coverage_mask,
    coverage_progress,
    format_progress,
    view_params,
)
from rpa_camera.calibration.pipeline import run
from rpa_camera.calibration.solve import CalibrationConfig
from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.calibration_views import fit_in_view, render_set, varied_view_set
from rpa_sim.render import Effects, SimCamera
from rpa_sim.render.trajectory import fronto_distance_m

BOARD = ChessboardTarget(9, 6, 0.03)
TRUTH = CameraModel.from_fov(640, 480, 70.0, D=(-0.25, 0.07, 0.001, -0.0008, -0.01), cx=322.5, cy=236.0)
CORNERS = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
GRID = [(u, v) for v in (0.2, 0.5, 0.8) for u in (0.2, 0.5, 0.8)]


# ---- coverage metrics, by hand ---------------------------------------------------------------
def grid_corners(x0: float, y0: float, dx: float, dy: float, cols: int = 4, rows: int = 3,
                 shear: float = 0.0) -> np.ndarray:
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.column_stack([x0 + c.ravel() * dx + shear * r.ravel() * dy, y0 + r.ravel() * dy]).astype(float)


def test_view_params_of_an_axis_aligned_board():
    # outline 300 x 200 px centred at (320, 240) in a 640 x 480 image
    pts = grid_corners(170.0, 140.0, 100.0, 100.0)
    p = view_params(pts, (4, 3), (640, 480))
    area = 300.0 * 200.0
    border = math.sqrt(area)
    assert p.size == pytest.approx(math.sqrt(area / (640 * 480)))
    assert p.x == pytest.approx((320.0 - border / 2) / (640 - border))
    assert p.y == pytest.approx((240.0 - border / 2) / (480 - border))
    assert p.skew == pytest.approx(0.0, abs=1e-12)


def test_view_params_skew_of_a_sheared_board():
    pts = grid_corners(100.0, 100.0, 50.0, 50.0, shear=math.tan(math.radians(20)))
    p = view_params(pts, (4, 3), (640, 480))
    # the angle at the upper-right corner is 90 - 20 deg: skew = 2 * |pi/2 - angle|
    assert p.skew == pytest.approx(2 * math.radians(20))


def test_coverage_progress_follows_ros_rules():
    views = [ViewParams(0.1, 0.2, 0.3, 0.1), ViewParams(0.9, 0.5, 0.5, 0.6)]
    prog, good = coverage_progress(views)
    by = {p.name: p for p in prog}
    assert by["X"].progress == 1.0  # range 0.8 > 0.7
    assert by["Y"].progress == pytest.approx(0.3 / 0.7)
    assert by["Size"].lo == 0.0 and by["Size"].progress == 1.0  # 0.5 / 0.4 > 1: small boards are not rewarded
    assert by["Skew"].progress == 1.0
    assert good is False  # Y is short
    assert coverage_progress([views[0]] * 40)[1] is True  # 40 views always suffice (ROS)
    assert "Y [####------]  43%" in format_progress(prog)


def test_sample_selector_drops_near_duplicates_and_fast_moves():
    sel = SampleSelector()
    assert sel.consider(ViewParams(0.5, 0.5, 0.3, 0.1))
    assert not sel.consider(ViewParams(0.55, 0.55, 0.35, 0.1))  # L1 distance 0.15 <= 0.2
    assert sel.consider(ViewParams(0.6, 0.6, 0.4, 0.1))  # 0.3
    moving = SampleSelector(max_speed_px=1.0)
    a = grid_corners(100, 100, 20, 20)
    assert not moving.consider(ViewParams(0.1, 0.1, 0.1, 0.1), a)  # no previous frame: speed unknown
    assert not moving.consider(ViewParams(0.9, 0.9, 0.1, 0.1), a + 3.0)  # moved 4.2 px
    assert moving.consider(ViewParams(0.5, 0.9, 0.1, 0.1), a + 3.5)  # moved 0.7 px


def test_coverage_mask_and_corner_boxes():
    quad = np.array([[0.0, 0.0], [320.0, 0.0], [320.0, 240.0], [0.0, 240.0]])  # the top-left quarter
    mask = coverage_mask([quad, quad], (640, 480), scale=0.25)
    assert mask.shape == (120, 160) and mask.max() == 2
    assert mask.mean() == pytest.approx(0.5, abs=0.02)  # 2 views x a quarter of the image
    cov = corner_coverage(mask)
    assert cov["top-left"] == pytest.approx(1.0) and cov["bottom-right"] == 0.0
    assert cov["top-right"] == 0.0 and cov["bottom-left"] == 0.0


# ---- each warning from a set built for it ------------------------------------------------------
@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(TRUTH, BOARD, effects=Effects(noise_sigma_dn=1.5, blur_sigma_px=0.5, seed=3))


D_NEAR = fronto_distance_m(BOARD, 70.0, 0.8)
D_FAR = fronto_distance_m(BOARD, 70.0, 0.3)
DISTANCES = list(np.geomspace(D_NEAR, D_FAR, 5))


def build(sim, positions, distances, tilt_range, seed: int = 5, roll: float = 10.0):
    rng = np.random.default_rng(seed)
    poses = []
    for i, (u, v) in enumerate(positions):
        t = rng.uniform(*tilt_range)
        a = rng.uniform(0, 2 * math.pi)
        d = distances[i % len(distances)] if isinstance(distances, list) else distances(rng)
        poses.append(fit_in_view(sim, u, v, d, t * math.cos(a), t * math.sin(a), rng.uniform(-roll, roll)))
    return poses


def codes_of(sim, poses, config: CalibrationConfig | None = None) -> tuple[set[str], object]:
    frames = render_set(sim, poses)
    result = run([(n, im) for n, im, _ in frames], BOARD, config=config)
    return {w.code for w in result.warnings}, result


def test_few_views(sim):
    codes, _r = codes_of(sim, varied_view_set(sim, 6, seed=1))
    assert "few_views" in codes
    # and those six views do not pin the focal length down: the uncertainty check says so too
    assert "poorly_constrained" in codes


def test_nearly_all_fronto_parallel(sim):
    codes, r = codes_of(sim, build(sim, CORNERS + GRID, DISTANCES, (0.0, 8.0)))
    assert max(v.tilt_deg for v in r.result.used_views) < 15
    assert "fronto_parallel" in codes and "steep" not in codes


def test_nearly_all_steep(sim):
    codes, r = codes_of(sim, build(sim, CORNERS[:2] + GRID[3:], DISTANCES[1:4], (52.0, 57.0), roll=5.0))
    assert len(r.result.used_views) >= 6
    assert "steep" in codes and "fronto_parallel" not in codes


def test_all_at_about_the_same_distance(sim):
    mid = math.sqrt(D_NEAR * D_FAR)
    codes, _r = codes_of(sim, build(sim, CORNERS + GRID, lambda rng: mid * rng.uniform(0.95, 1.05), (10.0, 40.0)))
    assert "same_distance" in codes and "fronto_parallel" not in codes and "steep" not in codes


def test_image_corners_never_covered(sim):
    centre = [(u, v) for u in (0.4, 0.5, 0.6) for v in (0.4, 0.5, 0.6)] + [(0.45, 0.55), (0.55, 0.45)]
    codes, r = codes_of(sim, build(sim, centre, DISTANCES, (10.0, 40.0)))
    assert "corners_uncovered" in codes
    w = next(w for w in r.warnings if w.code == "corners_uncovered")
    assert all(k in w.message for k in ("top-left", "top-right", "bottom-right", "bottom-left"))


def test_board_too_small(sim):
    far = fronto_distance_m(BOARD, 70.0, 0.2)
    codes, r = codes_of(sim, build(sim, CORNERS + GRID, lambda rng: far * rng.uniform(1.0, 1.15), (10.0, 35.0)))
    assert max(v.params.size for v in r.result.used_views) < 0.3
    assert "small_board" in codes


def test_high_rms_from_a_lens_the_model_cannot_follow():
    # a 100 deg fisheye calibrated as a pinhole with k3 fixed
    fish = CameraModel(640, 480, [[260.0, 0, 321.0], [0, 260.0, 238.5], [0, 0, 1]], D=(0.02, -0.01, 0.003, -0.001),
                       distortion_model="equidistant")
    sim = SimCamera(fish, BOARD, effects=Effects(noise_sigma_dn=1.5, seed=3))
    codes, r = codes_of(sim, varied_view_set(sim, 12, seed=1), CalibrationConfig(fix_k3=True, reject_outliers=False))
    assert r.result.rms_px > 1.0 and "high_rms" in codes


def test_thresholds_are_configurable(sim):
    frames = render_set(sim, varied_view_set(sim, 12, seed=1))
    result = run([(n, im) for n, im, _ in frames], BOARD).result
    assert "few_views" in {w.code for w in check_calibration(result, CheckThresholds(min_views=20))}
    assert "few_views" not in {w.code for w in check_calibration(result, CheckThresholds(min_views=12))}
    every = check_calibration(result, CheckThresholds(min_board_size=0.99, min_distance_ratio=50.0))
    assert {"small_board", "same_distance"} <= {w.code for w in every}
    assert all(w.advice and w.message for w in every)
