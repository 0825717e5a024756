"""Issue 9, sensor quality, in the library: sizes checked before allocation, non-finite results are errors,
the tasks per request capped. Each test reproduces a fault seen on the code before the fix."""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np
import pytest

from rpa_sensor_quality import envelope as envelope_mod
from rpa_sensor_quality.criteria import TARGETS, Criteria, get_criteria
from rpa_sensor_quality.envelope import envelope, point
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, footprint, gsd, target_size

MAVIC = Camera(5472, 3648, 77.0, camera_id="dji_mavic_2_pro")
BIRD = TARGETS["least_sandpiper"]


def _refused_cheaply(fn, match: str) -> tuple[float, int]:
    """Run ``fn``, which must raise SensorQualityError(match); return (seconds, peak bytes traced)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(SensorQualityError, match=match):
            fn()
        return time.perf_counter() - t0, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# ---- 1. every size limit is checked before any allocation ---------------------------------------------------
def test_huge_axis_is_refused_before_it_is_allocated():
    # Was: np.linspace(1, 120, steps) first (160 MB here; 8.8 GB for the CLI's 1:120:1e9), the limit only after.
    dt, peak = _refused_cheaply(
        lambda: envelope_mod.grid_axis("altitude", 1.0, 120.0, 20_000_000, min_value=0.0, strict=True),
        "exceed the limit")
    assert peak < 1_000_000, f"{peak / 1e6:.1f} MB allocated to refuse the axis"
    assert dt < 1.0


def test_huge_grid_of_two_fine_axes_is_refused_before_either_is_allocated():
    # 3 tasks x 3000 x 3000: each axis alone is allowed, the product is not; nothing of grid size is built.
    dt, peak = _refused_cheaply(
        lambda: envelope_mod.grid_axes((1.0, 120.0, 3000), (0.0, 100.0, 3000), 3), "exceeds the limit")
    assert peak < 200_000 and dt < 1.0
    dt, peak = _refused_cheaply(
        lambda: envelope_mod.grid_axes((1.0, 120.0, 1e9), (0.0, 100.0, 200), 3), "exceed the limit")
    assert peak < 200_000 and dt < 1.0


def test_the_grid_limit_still_admits_what_it_should():
    alt, gr = envelope_mod.grid_axes((1.0, 120.0, 200), (0.0, 100.0, 200), 3)
    assert alt.size == gr.size == 200 and alt[-1] == 120.0


# ---- 2. results that are not finite are errors -----------------------------------------------------------------
TINY_FOV = dict(width_px=5472, height_px=3648, hfov_deg=1e-300)


@pytest.mark.parametrize("call", ["point", "envelope", "size", "footprint"])
def test_hfov_1e_300_is_an_input_error_not_a_division_by_zero(call):
    # Was: ZeroDivisionError (an "internal error" in the node, a traceback in the CLI).
    with pytest.raises(SensorQualityError, match="hfov_deg"):
        cam = Camera(**TINY_FOV)
        if call == "point":
            point(cam, 5.0, 0.0, None, BIRD, get_criteria())
        elif call == "envelope":
            envelope(cam, BIRD, get_criteria(), np.linspace(1, 10, 5), np.linspace(0, 5, 5))
        elif call == "size":
            target_size(cam, 10, 10, 5.0)
        else:
            footprint(cam, 5.0)


def _unchecked_camera(hfov_deg: float) -> Camera:
    """A camera that skipped the input checks, to exercise the result checks behind them."""
    cam = Camera(5472, 3648, 77.0)
    object.__setattr__(cam, "hfov_deg", hfov_deg)
    return cam


def test_results_are_checked_even_when_the_inputs_got_through():
    cam = _unchecked_camera(1e-300)
    with pytest.raises(SensorQualityError, match="not a usable number"):
        point(cam, 5.0, 0.0, None, BIRD, get_criteria())
    with pytest.raises(SensorQualityError, match="not a usable number"):
        envelope(cam, BIRD, get_criteria(), np.linspace(1, 10, 5), np.linspace(0, 5, 5))
    with pytest.raises(SensorQualityError, match="not a usable number"):
        gsd(MAVIC, 1e-320)  # a subnormal altitude: GSD_avg underflows to 0


@pytest.mark.parametrize("call", ["point", "gsd", "envelope", "size"])
def test_altitude_1e300_is_refused_not_answered_with_gsd_inf(call):
    # Was: point() succeeded with GSD_avg inf, cycles 0, P 0.
    with pytest.raises(SensorQualityError, match="altitude_m must be at most"):
        if call == "point":
            point(MAVIC, 1e300, 0.0, None, BIRD, get_criteria())
        elif call == "gsd":
            gsd(MAVIC, [10.0, 1e300])
        elif call == "envelope":
            envelope(MAVIC, BIRD, get_criteria(), [10.0, 1e300], [0.0, 5.0])
        else:
            target_size(MAVIC, 10, 10, 1e300)
    with pytest.raises(SensorQualityError, match="ground_range_m must be at most"):
        point(MAVIC, 10.0, 1e300, None, BIRD, get_criteria())


def test_across_the_admitted_ranges_a_point_is_finite_or_a_clear_error():
    answered = refused = 0
    for cam in (Camera(1_000_000, 1, 1e-3), Camera(1, 1_000_000, 1.0), Camera(5472, 3648, 179.9)):
        for h in (1e-9, 1.0, 1e7):
            for g in (0.0, 1e3, 1e7):
                try:
                    r = point(cam, h, g, None, BIRD, get_criteria()).to_dict()
                except SensorQualityError as exc:
                    refused += 1
                    assert "horizon" in str(exc) or "not a usable number" in str(exc), str(exc)
                    continue
                answered += 1
                for key in ("gsd_h_m", "gsd_v_m", "gsd_avg_m", "pixel_density_px_per_m", "cycles"):
                    assert math.isfinite(r[key]) and r[key] > 0, (cam, h, g, key, r[key])
                assert all(math.isfinite(t["probability"]) for t in r["tasks"])
    assert answered > 20 and refused >= 1  # 1e7 m away at 1 nm altitude: the target is on the horizon


# ---- 3. the work per request is capped ---------------------------------------------------------------------------
def test_100000_tasks_are_refused_at_once():
    # Was: accepted; the envelope then took 4 s (single-threaded node blocked).
    n = 100_000
    names, n50 = [f"t{i}" for i in range(n)], [1.0] * n
    t0 = time.perf_counter()
    with pytest.raises(SensorQualityError, match="100000 tasks requested; at most 32"):
        get_criteria("thesis", names, n50)
    assert time.perf_counter() - t0 < 0.1
    big = Criteria("big", "johnson", dict(zip(names, n50, strict=True)))  # built by hand, past get_criteria
    t0 = time.perf_counter()
    with pytest.raises(SensorQualityError, match="at most 32"):
        envelope(MAVIC, BIRD, big, [1.0, 2.0], [0.0, 1.0])
    with pytest.raises(SensorQualityError, match="at most 32"):
        point(MAVIC, 5.0, 0.0, None, BIRD, big)
    assert time.perf_counter() - t0 < 0.1


def test_the_task_cap_admits_32_and_is_a_parameter():
    names = [f"t{i}" for i in range(32)]
    crit = get_criteria("thesis", names, [1.0 + i for i in range(32)])
    assert len(envelope(MAVIC, BIRD, crit, [1.0, 2.0], [0.0, 1.0]).limits) == 32
    with pytest.raises(SensorQualityError, match="at most 4"):
        get_criteria("thesis", names[:5], [1.0] * 5, max_tasks=4)
