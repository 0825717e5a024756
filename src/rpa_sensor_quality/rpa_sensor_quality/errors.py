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


# Ranges with physical sense. Inside them every result of the model is a finite number; the
# results are still checked (:func:`finite_result`), so a combination at the edges is an error too.
MIN_FOV_DEG = 1e-3  # 3.6 arcsec, narrower than any telescope camera a drone carries
MAX_PIXELS = 1_000_000  # per side of an image
MAX_DISTANCE_M = 1e7  # altitude and ground range: 10 000 km (beyond low Earth orbit)
MIN_SIZE_M = 1e-6  # target height / width: 1 um
MAX_SIZE_M = 1e5  # 100 km
MAX_THRESHOLD = 1e6  # N50 in cycles, or px/m
MIN_THRESHOLD = 1e-6
MAX_TASK_NAME = 100  # characters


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


def _within(name: str, v: float, lo: float | None, hi: float, unit: str) -> None:
    u = f" {unit}" if unit else ""
    if lo is not None and v < lo:
        raise SensorQualityError(f"{name} must be at least {lo:g}{u}, got {v:g}")
    if v > hi:
        raise SensorQualityError(f"{name} must be at most {hi:g}{u}, got {v:g}")


def distance(name: str, value: float, *, zero_ok: bool = False) -> float:
    """An altitude (> 0) or, with ``zero_ok``, a ground range (>= 0); at most MAX_DISTANCE_M."""
    v = non_negative(name, value) if zero_ok else positive(name, value)
    _within(name, v, None, MAX_DISTANCE_M, "m")
    return v


def distances(name: str, value: object, *, zero_ok: bool = False) -> np.ndarray:
    """:func:`distance` for an array of them."""
    a = array(name, value, min_value=0.0, strict=not zero_ok)
    _within(name, float(a.max()), None, MAX_DISTANCE_M, "m")
    return a


def size_m(name: str, value: float) -> float:
    """A physical size of a target: > 0, in [MIN_SIZE_M, MAX_SIZE_M]."""
    v = positive(name, value)
    _within(name, v, MIN_SIZE_M, MAX_SIZE_M, "m")
    return v


def threshold(name: str, value: float) -> float:
    """A task threshold (N50 in cycles, or px/m): > 0, in [MIN_THRESHOLD, MAX_THRESHOLD]."""
    v = positive(name, value)
    _within(name, v, MIN_THRESHOLD, MAX_THRESHOLD, "")
    return v


def finite_result(what: str, value: object, *, positive: bool = False) -> None:
    """A computed result must be finite (and > 0 when ``positive``), else the inputs are beyond the model."""
    a = np.asarray(value, dtype=np.float64)
    bad = ~np.isfinite(a)
    if positive:
        bad |= a <= 0.0
    if np.any(bad):
        v = float(a[bad].flat[0])
        raise SensorQualityError(f"{what} is {v:g}, not a usable number: the inputs are beyond what the model "
                                 "can compute (check the field of view, the distances and the target size)")


def pixels(name: str, value: int) -> int:
    """A pixel count: a whole number > 0, at most MAX_PIXELS."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise SensorQualityError(f"{name} must be a whole number of pixels, got {value!r}") from None
    if not math.isfinite(f) or f != int(f):
        raise SensorQualityError(f"{name} must be a whole number of pixels, got {value!r}")
    if int(f) <= 0:
        raise SensorQualityError(f"{name} must be > 0 pixels, got {int(f)}")
    if int(f) > MAX_PIXELS:
        raise SensorQualityError(f"{name} must be at most {MAX_PIXELS} pixels, got {int(f)}")
    return int(f)


def fov_deg(name: str, value: float) -> float:
    v = finite(name, value)
    if not 0.0 < v < 180.0:
        raise SensorQualityError(f"{name} must be in (0, 180) degrees, got {v:g}")
    if v < MIN_FOV_DEG:
        raise SensorQualityError(f"{name} must be at least {MIN_FOV_DEG:g} degrees, got {v:g}")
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
