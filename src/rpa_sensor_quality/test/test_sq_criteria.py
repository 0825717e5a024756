"""Johnson criteria (Eqs 4.5, 4.7, 4.8), the named criteria sets and their inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rpa_sensor_quality.criteria import (
    CRITERIA,
    TARGETS,
    Target,
    critical_dimension,
    cycles,
    get_criteria,
    johnson_probability,
    required_ratio,
)
from rpa_sensor_quality.errors import SensorQualityError


def test_least_sandpiper_critical_dimension():
    # Eq 4.5: sqrt(78 mm * 31 mm) = sqrt(2418) mm = 49.17 mm (thesis: ~50 mm).
    assert TARGETS["least_sandpiper"].critical_dimension_m == pytest.approx(0.049173, abs=1e-6)
    assert critical_dimension(4.0, 1.0) == 2.0


def test_cycles_by_hand():
    # Eq 4.7: a 50 mm target at 5 mm/px is 10 px, 5 cycles.
    assert float(cycles(0.05, 0.005)) == pytest.approx(5.0)


def test_johnson_probability_by_hand():
    # At N = N50: x = 1, x^E = 1, P = 1/2 for any E.
    assert float(johnson_probability(3.0, 3.0)) == pytest.approx(0.5)
    # x = 2: E = 2.7 + 1.4 = 4.1, 2^4.1 = 17.1484, P = 17.1484 / 18.1484 = 0.94490.
    assert float(johnson_probability(12.0, 6.0)) == pytest.approx(17.148375 / 18.148375, rel=1e-6)
    # x = 0.5: E = 3.05, 0.5^3.05 = 0.120742, P = 0.120742 / 1.120742 = 0.107734.
    assert float(johnson_probability(0.375, 0.75)) == pytest.approx(0.1077343, rel=1e-5)


def test_johnson_probability_edges_and_monotonic():
    n = np.array([0.0, 1e-12, 0.1, 1.0, 10.0, 1e3, 1e12])
    p = johnson_probability(n, 1.0)
    assert p[0] == 0.0 and p[-1] == 1.0
    assert np.all(np.isfinite(p)) and np.all(np.diff(p) >= 0)


@pytest.mark.parametrize("p", [1e-6, 0.1, 0.5, 0.8, 0.95, 0.999999])
def test_required_ratio_inverts_eq_4_8(p):
    x = required_ratio(p)
    assert float(johnson_probability(x, 1.0)) == pytest.approx(p, rel=1e-9, abs=1e-12)


def test_named_criteria_values():
    assert dict(CRITERIA["thesis"].thresholds) == {"detection": 0.75, "recognition": 3.0, "identification": 6.0}
    assert dict(CRITERIA["johnson"].thresholds) == {"detection": 1.0, "recognition": 4.0, "identification": 6.4}
    assert dict(CRITERIA["dori"].thresholds) == {"detection": 25.0, "observation": 62.0, "recognition": 125.0,
                                                 "identification": 250.0}
    assert get_criteria("").name == "thesis"


def test_dori_is_pass_fail_on_pixel_density():
    dori = get_criteria("dori", ["identification"])
    # 250 px/m = 4 mm/px.
    assert float(dori.probability("identification", 0.0039, 1.0)) == 1.0
    assert float(dori.probability("identification", 0.0041, 1.0)) == 0.0
    assert dori.max_gsd_m("identification", 0.9, 1.0) == pytest.approx(0.004)


def test_max_gsd_meets_the_probability():
    thesis = get_criteria("thesis")
    dc = 0.05
    for task in thesis.tasks:
        g = thesis.max_gsd_m(task, 0.8, dc)
        assert float(thesis.probability(task, g, dc)) == pytest.approx(0.8, rel=1e-9)
        assert float(thesis.probability(task, g * 1.01, dc)) < 0.8 < float(thesis.probability(task, g * 0.99, dc))


def test_custom_thresholds_and_selection():
    c = get_criteria("thesis", ["identification", "bolt"], [6.0, 9.5])
    assert c.tasks == ("identification", "bolt") and c.threshold("bolt") == 9.5
    assert get_criteria("johnson", ["recognition"]).tasks == ("recognition",)


@pytest.mark.parametrize(("args", "match"), [
    (("nope",), "unknown criteria 'nope'"),
    (("thesis", ["observation"]), "unknown task 'observation'"),
    (("thesis", ["detection", "detection"]), "repeated"),
    (("thesis", [], [1.0]), "need the tasks"),
    (("thesis", ["detection"], [1.0, 2.0]), "one per task"),
    (("thesis", ["detection"], [-1.0]), "must be > 0"),
    (("thesis", ["detection"], [float("nan")]), "finite"),
    (("thesis", [""], [1.0]), "non-empty"),
])
def test_bad_criteria_requests(args, match):
    with pytest.raises(SensorQualityError, match=match):
        get_criteria(*args)


@pytest.mark.parametrize("p", [0.0, 1.0, -0.1, float("nan")])
def test_required_probability_must_be_open_interval(p):
    with pytest.raises(SensorQualityError, match="required_probability"):
        required_ratio(p)


def test_target_validation():
    with pytest.raises(SensorQualityError, match="target height_m must be > 0"):
        Target(-0.1, 0.2)
    with pytest.raises(SensorQualityError, match="finite"):
        Target(0.1, math.inf)
