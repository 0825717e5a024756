"""Error type and input checks of rpa_sensor_quality.

Every check raises :class:`SensorQualityError` (a :class:`rpa_common.errors.UserError`)
with the offending input named, so a CLI prints one line and a service answers
``success=false`` with the same text.
"""

from __future__ import annotations

import math

import numpy as np
from rpa_common.errors import UserError


class SensorQualityError(UserError):
    """Input that the sensor-quality model cannot use (NaN, out of range, unknown camera, ...)."""


def finite(name: str, value: float) -> float:
    """``value`` as a float; it must be a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SensorQualityError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise SensorQualityError(f"{name} must be finite, got {v}")
    return v


def positive(name: str, value: float) -> float:
    v = finite(name, value)
    if v <= 0.0:
        raise SensorQualityError(f"{name} must be > 0, got {v:g}")
    return v


def non_negative(name: str, value: float) -> float:
    v = finite(name, value)
    if v < 0.0:
        raise SensorQualityError(f"{name} must be >= 0, got {v:g}")
    return v


def pixels(name: str, value: int) -> int:
    """A pixel count: a whole number > 0."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise SensorQualityError(f"{name} must be a whole number of pixels, got {value!r}") from None
    if not math.isfinite(f) or f != int(f):
        raise SensorQualityError(f"{name} must be a whole number of pixels, got {value!r}")
    if int(f) <= 0:
        raise SensorQualityError(f"{name} must be > 0 pixels, got {int(f)}")
    return int(f)


def fov_deg(name: str, value: float) -> float:
    v = finite(name, value)
    if not 0.0 < v < 180.0:
        raise SensorQualityError(f"{name} must be in (0, 180) degrees, got {v:g}")
    return v


def look_angle_deg(name: str, value: float) -> float:
    v = finite(name, value)
    if not 0.0 <= v < 90.0:
        raise SensorQualityError(f"{name} must be in [0, 90) degrees from nadir, got {v:g}")
    return v


def probability(name: str, value: float) -> float:
    v = finite(name, value)
    if not 0.0 < v < 1.0:
        raise SensorQualityError(f"{name} must be in (0, 1), got {v:g}")
    return v


def array(name: str, value: object, *, min_value: float | None = None, strict: bool = False) -> np.ndarray:
    """``value`` as a float64 array (a scalar gives a 0-d array); all finite, not empty, bounded below.

    ``strict`` makes ``min_value`` exclusive (values must be > ``min_value``).
    """
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SensorQualityError(f"{name} must be numbers, got {value!r}") from None
    if a.size == 0:
        raise SensorQualityError(f"{name} is empty")
    if not np.all(np.isfinite(a)):
        raise SensorQualityError(f"{name} must be finite (got NaN or inf)")
    if min_value is not None:
        bad = a <= min_value if strict else a < min_value
        if np.any(bad):
            op = ">" if strict else ">="
            raise SensorQualityError(f"{name} must be {op} {min_value:g}, got {float(a[bad].flat[0]):g}")
    return a
