"""The envelope grid against the point formulas, and the inverse solve against the forward model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_sensor_quality.criteria import TARGETS, Target, get_criteria
from rpa_sensor_quality.envelope import envelope, grid_axis, point, task_limit
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, footprint, gsd

MAVIC = Camera(5472, 3648, 77.0, camera_id="dji_mavic_2_pro")
BIRD = TARGETS["least_sandpiper"]
THESIS = get_criteria("thesis")
ALT = np.linspace(1.0, 60.0, 61)
GR = np.linspace(0.0, 40.0, 41)


def _p(task: str, h: float, g: float, look: float | None = None, crit=THESIS) -> float:
    return float(crit.probability(task, gsd(MAVIC, h, g, look).avg_m, BIRD.critical_dimension_m))


@pytest.mark.parametrize("look", [None, 25.0])
def test_grid_equals_point_queries(look):
    env = envelope(MAVIC, BIRD, THESIS, ALT, GR, 0.5, look)
    assert env.probability.shape == (3, ALT.size, GR.size)
    for a, g in [(0, 0), (10, 3), (37, 40), (60, 17)]:
        r = point(MAVIC, ALT[a], GR[g], look, BIRD, THESIS)
        assert env.gsd_avg_m[a, g] == pytest.approx(float(r.gsd.avg_m), rel=1e-12)
        for i, t in enumerate(THESIS.tasks):
            assert env.probability[i, a, g] == pytest.approx(r.probability[t], rel=1e-12, abs=1e-15)


def test_nadir_max_altitude_by_hand():
    # Identification at P = 0.5: N = N50 = 6 cycles, so GSD_avg = d_c / 12; at nadir GSD_avg = k h.
    lim = task_limit(MAVIC, BIRD, THESIS, "identification", 0.5, GR)
    k = math.sqrt(MAVIC.gsd_h_per_m * MAVIC.gsd_v_per_m)
    assert lim.max_gsd_m == pytest.approx(BIRD.critical_dimension_m / 12.0)
    assert lim.max_altitude_m == pytest.approx(BIRD.critical_dimension_m / 12.0 / k)
    assert lim.max_altitude_m == pytest.approx(15.99, abs=0.01)
    assert _p("identification", lim.max_altitude_m, 0.0) == pytest.approx(0.5, rel=1e-9)


@pytest.mark.parametrize("p_req", [0.2, 0.5, 0.9])
@pytest.mark.parametrize("task", ["detection", "recognition", "identification"])
def test_inverse_solve_satisfies_forward_model(task, p_req):
    gr = np.concatenate([[0.0, 0.05, 0.2], np.linspace(0.5, 400.0, 400)])  # small ranges: tiny lower roots
    lim = task_limit(MAVIC, BIRD, THESIS, task, p_req, gr)
    feasible = np.isfinite(lim.limit_high_m)
    assert feasible[0] and np.any(~feasible)  # the region ends inside this range
    for g, lo, hi in zip(gr[feasible], lim.limit_low_m[feasible], lim.limit_high_m[feasible], strict=True):
        assert lo <= hi
        assert _p(task, hi, g) == pytest.approx(p_req, rel=1e-7)
        assert _p(task, hi * 1.01, g) < p_req
        if g > 0:
            assert _p(task, lo, g) == pytest.approx(p_req, rel=1e-7)
            assert _p(task, lo * 0.99, g) < p_req
            assert _p(task, 0.5 * (lo + hi), g) > p_req
    # Just outside the last ground range no altitude meets it: the best altitude is GR / sqrt(2).
    g_out = lim.max_ground_range_m * 1.001
    assert _p(task, g_out / math.sqrt(2.0), g_out) < p_req
    assert _p(task, lim.max_ground_range_m / math.sqrt(2.0), lim.max_ground_range_m) == pytest.approx(p_req, 1e-7)
    hs = np.linspace(0.01, 3.0 * lim.max_altitude_m, 4001)
    assert max(_p(task, h, g_out) for h in hs[::20]) < p_req


def test_limits_bound_the_grids_feasible_points():
    env = envelope(MAVIC, BIRD, THESIS, ALT, GR, 0.5)
    for i, lim in enumerate(env.limits):
        ok = env.probability[i] >= 0.5
        for j in range(GR.size):
            rows = ALT[ok[:, j]]
            if rows.size:
                assert lim.limit_low_m[j] <= rows.min() + 1e-9
                assert rows.max() <= lim.limit_high_m[j] + 1e-9
            else:
                assert np.isnan(lim.limit_high_m[j]) or not np.any(
                    (lim.limit_low_m[j] <= ALT) & (lim.limit_high_m[j] >= ALT))


def test_fixed_look_angle_region_is_a_disc():
    look = 40.0
    lim = task_limit(MAVIC, BIRD, THESIS, "recognition", 0.5, GR, look)
    feasible = np.isfinite(lim.limit_high_m)
    r = np.hypot(lim.limit_high_m[feasible], GR[feasible])
    np.testing.assert_allclose(r, lim.max_altitude_m, rtol=1e-12)
    for g, hi in zip(GR[feasible], lim.limit_high_m[feasible], strict=True):
        if hi > 0:
            assert _p("recognition", hi, g, look) == pytest.approx(0.5, rel=1e-9)


def test_footprint_reported_at_the_max_altitude():
    env = envelope(MAVIC, BIRD, THESIS, ALT, GR, 0.5)
    for lim in env.limits:
        ref = footprint(MAVIC, lim.max_altitude_m)
        assert lim.footprint.area_m2 == pytest.approx(ref.area_m2)
        assert lim.footprint.near_width_m == pytest.approx(2 * lim.max_altitude_m * math.tan(math.radians(38.5)))


def test_dori_envelope_is_a_threshold_map():
    dori = get_criteria("dori")
    env = envelope(MAVIC, BIRD, dori, ALT, GR, 0.5)
    assert set(np.unique(env.probability)) <= {0.0, 1.0}
    i = dori.tasks.index("identification")
    np.testing.assert_array_equal(env.probability[i] == 1.0, 1.0 / env.gsd_avg_m >= 250.0)
    assert env.limits[i].max_altitude_m == pytest.approx(
        0.004 / math.sqrt(MAVIC.gsd_h_per_m * MAVIC.gsd_v_per_m))


def test_grid_axis_and_validation():
    np.testing.assert_allclose(grid_axis("altitude", 1, 3, 3, min_value=0.0, strict=True), [1, 2, 3])
    assert grid_axis("x", 5, 5, 1, min_value=0.0, strict=False).tolist() == [5.0]
    for args, match in [((1, 3, 0), "empty grid"), ((3, 1, 5), "below its min"), ((1, 3, 1), "1 step"),
                        ((2, 2, 4), "min == max"), ((0, 3, 4), "must be > 0"), ((1, math.nan, 3), "finite"),
                        ((1, 3, 2.5), "whole number")]:
        with pytest.raises(SensorQualityError, match=match):
            grid_axis("altitude", *args, min_value=0.0, strict=True)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"required_probability": 1.0}, "required_probability"),
    ({"look_angle_deg": 95.0}, "look_angle_deg"),
    ({"altitude_m": []}, "altitude_m is empty"),
    ({"ground_range_m": [-1.0, 2.0]}, "ground_range_m must be >= 0"),
    ({"max_points": 10}, "exceeds the limit"),
])
def test_envelope_rejects_bad_input(kwargs, match):
    args = {"altitude_m": ALT, "ground_range_m": GR, "required_probability": 0.5, **kwargs}
    with pytest.raises(SensorQualityError, match=match):
        envelope(MAVIC, BIRD, THESIS, **args)


def test_to_dict_is_json_clean():
    import json

    env = envelope(MAVIC, Target(0.078, 0.031), THESIS, ALT[:5], GR[:4], 0.5)
    d = json.loads(json.dumps(env.to_dict(), allow_nan=False))
    assert np.array(d["probability"]["detection"]).shape == (5, 4)
    assert [t["task"] for t in d["tasks"]] == list(THESIS.tasks)
