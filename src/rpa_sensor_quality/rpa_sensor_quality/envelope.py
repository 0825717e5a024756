"""The operational envelope: task probabilities over altitude x ground range, and its inverse.

Forward: for every grid point (altitude h above the target, ground range GR), GSD_avg
(Eqs 4.3-4.6), cycles N (Eq 4.7) and P per task (Eq 4.8).

Inverse: a task met with probability >= p needs GSD_avg <= G (from the criteria). With
k = sqrt(kH kV) the GSD per metre of range at nadir:

- camera pointing at the target, cos theta = h / R, so GSD_avg = k R^1.5 / h^0.5. The feasible
  altitudes at ground range GR form the interval where (h^2 + GR^2)^1.5 / h <= (G / k)^2. It is
  widest at h = GR / sqrt(2) (look angle 54.7 deg), so the feasible region ends at
  GR_max = (G / k) / (1.5^0.75 2^0.25); at nadir it reaches h_max = G / k.
- fixed look angle theta0: GSD_avg = k R / sqrt(cos theta0), a disc R <= G sqrt(cos theta0) / k.

The interval ends are the roots of a cubic, in closed form.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rpa_sensor_quality import errors as chk
from rpa_sensor_quality.criteria import MAX_TASKS, Criteria, Target, check_task_count, cycles
from rpa_sensor_quality.errors import SensorQualityError
from rpa_sensor_quality.optics import Camera, Footprint, Gsd, _footprint, footprint, gsd, gsd_avg_grid

MAX_GRID_POINTS = 4_000_000  # tasks x altitudes x ground ranges, a guard against a runaway request


def axis_spec(name: str, start: float, stop: float, steps: float, *, min_value: float, strict: bool,
              max_steps: int = MAX_GRID_POINTS) -> tuple[float, float, int]:
    """Validate an evenly spaced inclusive axis (one step needs start == stop) without building it.

    Distances are bounded like any altitude or ground range; ``steps`` above ``max_steps`` is
    refused here, before anything the size of the axis is allocated.
    """
    a = chk.finite(f"{name} min", start)
    b = chk.finite(f"{name} max", stop)
    n = chk.finite(f"{name} steps", steps)
    if n != int(n) or n < 1:
        raise SensorQualityError(f"{name} steps must be a whole number >= 1 (an empty grid has no points), got {steps}")
    if n > max_steps:
        raise SensorQualityError(f"{name} steps {n:.0f} exceed the limit of {max_steps} points")
    n = int(n)
    chk.array(f"{name} min", a, min_value=min_value, strict=strict)
    if b < a:
        raise SensorQualityError(f"{name} max ({b:g}) is below its min ({a:g})")
    zero_ok = not strict and min_value <= 0.0
    chk.distance(f"{name} min", a, zero_ok=zero_ok)
    chk.distance(f"{name} max", b, zero_ok=zero_ok)
    if n == 1 and b != a:
        raise SensorQualityError(f"{name} has 1 step but min {a:g} != max {b:g}; give steps >= 2")
    if n > 1 and b == a:
        raise SensorQualityError(f"{name} has {n} steps but min == max ({a:g})")
    return a, b, n


def grid_axis(name: str, start: float, stop: float, steps: float, *, min_value: float, strict: bool,
              max_steps: int = MAX_GRID_POINTS) -> np.ndarray:
    """An evenly spaced inclusive axis; one step needs start == stop. Checked before it is allocated."""
    a, b, n = axis_spec(name, start, stop, steps, min_value=min_value, strict=strict, max_steps=max_steps)
    return np.linspace(a, b, n)


def check_grid_size(n_tasks: int, n_altitudes: int, n_ground_ranges: int, max_points: int = MAX_GRID_POINTS) -> None:
    """Refuse tasks x altitudes x ground ranges above ``max_points`` (plain integer arithmetic, no allocation)."""
    n = int(n_tasks) * int(n_altitudes) * int(n_ground_ranges)
    if n > max_points:
        raise SensorQualityError(f"grid of {n_tasks} tasks x {n_altitudes} x {n_ground_ranges} = {n} points "
                                 f"exceeds the limit of {max_points}")


def grid_axes(altitude: tuple[float, float, float], ground_range: tuple[float, float, float], n_tasks: int,
              max_points: int = MAX_GRID_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """The altitude and ground-range axes of an envelope from (min, max, steps) each.

    Both axes and the size of the whole grid are checked first; only then is anything allocated.
    """
    alt = axis_spec("altitude", *altitude, min_value=0.0, strict=True, max_steps=max_points)
    gr = axis_spec("ground range", *ground_range, min_value=0.0, strict=False, max_steps=max_points)
    check_grid_size(n_tasks, alt[2], gr[2], max_points)
    return np.linspace(*alt), np.linspace(*gr)


@dataclass(frozen=True)
class TaskLimit:
    """Where one task is met with the required probability (the inverse solve)."""

    task: str
    threshold: float
    max_gsd_m: float
    max_altitude_m: float  # at nadir (ground range 0)
    max_ground_range_m: float
    limit_low_m: np.ndarray  # per grid ground range: lowest feasible altitude (NaN: none)
    limit_high_m: np.ndarray  # per grid ground range: highest feasible altitude (NaN: none)
    footprint: Footprint  # nadir frame footprint at max_altitude_m


@dataclass(frozen=True)
class Envelope:
    camera: Camera
    target: Target
    criteria: Criteria
    required_probability: float
    look_angle_deg: float | None
    altitude_m: np.ndarray  # (A,)
    ground_range_m: np.ndarray  # (G,)
    gsd_avg_m: np.ndarray  # (A, G)
    probability: np.ndarray  # (T, A, G)
    limits: tuple[TaskLimit, ...]
    compute_time_s: float

    @property
    def tasks(self) -> tuple[str, ...]:
        return self.criteria.tasks

    def to_dict(self, grids: bool = True) -> dict:
        d = {
            "camera": camera_dict(self.camera),
            "target": {"height_m": self.target.height_m, "width_m": self.target.width_m,
                       "critical_dimension_m": self.target.critical_dimension_m},
            "criteria": self.criteria.name,
            "threshold_unit": self.criteria.unit,
            "required_probability": self.required_probability,
            "look_angle_deg": self.look_angle_deg,
            "compute_time_ms": self.compute_time_s * 1e3,
            "tasks": [{
                "task": lim.task, "threshold": lim.threshold, "max_gsd_m": lim.max_gsd_m,
                "max_altitude_m": lim.max_altitude_m, "max_ground_range_m": lim.max_ground_range_m,
                "footprint_at_max_altitude": footprint_dict(lim.footprint),
                **({"limit_altitude_low_m": _json_list(lim.limit_low_m),
                    "limit_altitude_high_m": _json_list(lim.limit_high_m)} if grids else {}),
            } for lim in self.limits],
        }
        if grids:
            d["altitude_m"] = self.altitude_m.tolist()
            d["ground_range_m"] = self.ground_range_m.tolist()
            d["gsd_avg_m"] = self.gsd_avg_m.tolist()
            d["probability"] = {t: self.probability[i].tolist() for i, t in enumerate(self.tasks)}
        return d


def camera_dict(camera: Camera) -> dict:
    return {"camera_id": camera.camera_id, "name": camera.name, "image_width_px": camera.width_px,
            "image_height_px": camera.height_px, "hfov_deg": camera.hfov_deg, "vfov_deg": camera.vfov_deg,
            "source": camera.source}


def footprint_dict(fp: Footprint) -> dict:
    return {"altitude_m": fp.altitude_m, "tilt_deg": fp.tilt_deg, "near_m": fp.near_m, "far_m": _num(fp.far_m),
            "near_width_m": fp.near_width_m, "far_width_m": _num(fp.far_width_m), "area_m2": _num(fp.area_m2),
            "corners_m": [[_num(x), _num(y)] for x, y in fp.corners_m]}


def _num(v: float) -> float | str:
    """JSON has no inf/NaN: write them as strings."""
    return v if math.isfinite(v) else str(v)


def _json_list(a: np.ndarray) -> list:
    return [None if not math.isfinite(v) else v for v in a.tolist()]


def _check_look_angle(look_angle_deg: float | None) -> float | None:
    return None if look_angle_deg is None else chk.look_angle_deg("look_angle_deg", look_angle_deg)


def envelope(camera: Camera, target: Target, criteria: Criteria, altitude_m: Sequence[float] | np.ndarray,
             ground_range_m: Sequence[float] | np.ndarray, required_probability: float = 0.5,
             look_angle_deg: float | None = None, max_points: int = MAX_GRID_POINTS,
             max_tasks: int = MAX_TASKS) -> Envelope:
    """Probability grids over altitude (rows) x ground range (columns) for each task, and the limits.

    The task count and the grid size are checked before the grids are computed, and every
    result must be finite (else :class:`SensorQualityError`).
    """
    t0 = time.perf_counter()
    p_req = chk.probability("required_probability", required_probability)
    look = _check_look_angle(look_angle_deg)
    check_task_count(len(criteria.tasks), max_tasks)
    n_alt, n_gr = np.size(altitude_m), np.size(ground_range_m)
    check_grid_size(len(criteria.tasks), n_alt, n_gr, max_points)
    alt = chk.distances("altitude_m", altitude_m).reshape(-1)
    gr = chk.distances("ground_range_m", ground_range_m, zero_ok=True).reshape(-1)
    g_avg = gsd_avg_grid(camera, alt, gr, look)
    chk.finite_result("GSD_avg", g_avg, positive=True)
    dc = target.critical_dimension_m
    prob = np.empty((len(criteria.tasks), alt.size, gr.size))
    for i, task in enumerate(criteria.tasks):
        prob[i] = criteria.probability(task, g_avg, dc)
    chk.finite_result("probability", prob)
    limits = tuple(task_limit(camera, target, criteria, task, p_req, gr, look) for task in criteria.tasks)
    return Envelope(camera, target, criteria, p_req, look, alt, gr, g_avg, prob, limits, time.perf_counter() - t0)


def task_limit(camera: Camera, target: Target, criteria: Criteria, task: str, required_probability: float,
               ground_range_m: np.ndarray, look_angle_deg: float | None = None) -> TaskLimit:
    """The inverse solve for one task: largest altitude at nadir and the feasible-altitude band per ground range."""
    g_max = criteria.max_gsd_m(task, required_probability, target.critical_dimension_m)
    gr = np.asarray(ground_range_m, dtype=np.float64)
    k = math.sqrt(camera.gsd_h_per_m * camera.gsd_v_per_m)
    chk.finite_result(f"{task}: largest GSD_avg", g_max, positive=True)
    chk.finite_result("GSD per metre of range", k, positive=True)
    if look_angle_deg is None:
        c = (g_max / k) ** 2
        h_max = g_max / k
        gr_max = (g_max / k) / (1.5**0.75 * 2.0**0.25)
        low, high = _pointing_band(gr, c)
    else:
        r_max = g_max * math.sqrt(math.cos(math.radians(look_angle_deg))) / k
        h_max = gr_max = r_max
        ok = gr <= r_max
        high = np.where(ok, np.sqrt(np.clip(r_max**2 - gr**2, 0.0, None)), np.nan)
        low = np.where(ok, 0.0, np.nan)
    chk.finite_result(f"{task}: largest altitude / ground range", [h_max, gr_max], positive=True)
    return TaskLimit(task, criteria.threshold(task), g_max, h_max, gr_max, low, high,
                     _footprint(camera, h_max, 0.0))


def _pointing_band(gr: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """Solve (h^2 + GR^2)^1.5 / h = c for its two roots at each GR (NaN where none).

    In u = h^2 this is the cubic (u + GR^2)^3 = c^2 u. With t = u + GR^2 it is the depressed
    cubic t^3 - c^2 t + c^2 GR^2 = 0, which has three real roots where the region exists
    (trigonometric form). The largest gives the upper altitude and the negative one is
    spurious; the lower altitude comes from Vieta (u_low u_high u_neg = -GR^6), which avoids
    the cancellation in t - GR^2 when u_low is tiny.
    """
    g2 = gr * gr
    arg = -1.5 * math.sqrt(3.0) * g2 / c
    feasible = arg >= -1.0  # the same as GR <= GR_max
    phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
    scale = 2.0 * c / math.sqrt(3.0)
    u_high = scale * np.cos(phi) - g2
    u_neg = scale * np.cos(phi - 4.0 * math.pi / 3.0) - g2
    u_low = np.minimum(-(g2 * g2 * g2) / (u_high * u_neg), u_high)
    high = np.where(feasible, np.sqrt(np.clip(u_high, 0.0, None)), np.nan)
    low = np.where(feasible, np.sqrt(np.clip(u_low, 0.0, None)), np.nan)
    return low, high


@dataclass(frozen=True)
class PointResult:
    camera: Camera
    target: Target | None
    criteria: Criteria | None
    gsd: Gsd
    cycles: float
    probability: dict[str, float]
    footprint: Footprint

    def to_dict(self) -> dict:
        g = self.gsd
        return {
            "camera": camera_dict(self.camera),
            "altitude_m": float(g.geometry.altitude_m), "ground_range_m": float(g.geometry.ground_range_m),
            "slant_range_m": float(g.geometry.slant_range_m), "look_angle_deg": float(g.geometry.look_angle_deg),
            "gsd_h_m": float(g.h_m), "gsd_v_m": float(g.v_m), "gsd_avg_m": float(g.avg_m),
            "pixel_density_px_per_m": 1.0 / float(g.avg_m),
            "target": None if self.target is None else {
                "height_m": self.target.height_m, "width_m": self.target.width_m,
                "critical_dimension_m": self.target.critical_dimension_m},
            "cycles": self.cycles if self.target is not None else None,
            "criteria": None if self.criteria is None else self.criteria.name,
            "threshold_unit": None if self.criteria is None else self.criteria.unit,
            "tasks": [] if self.criteria is None else [
                {"task": t, "threshold": self.criteria.threshold(t), "probability": p}
                for t, p in self.probability.items()],
            "footprint": footprint_dict(self.footprint),
        }


def point(camera: Camera, altitude_m: float, ground_range_m: float = 0.0, look_angle_deg: float | None = None,
          target: Target | None = None, criteria: Criteria | None = None, max_tasks: int = MAX_TASKS) -> PointResult:
    """GSD, cycles and task probabilities at one position; the footprint is that of the camera at the look angle."""
    h = chk.distance("altitude_m", altitude_m)
    gr = chk.distance("ground_range_m", ground_range_m, zero_ok=True)
    if criteria is not None:
        check_task_count(len(criteria.tasks), max_tasks)
    g = gsd(camera, h, gr, _check_look_angle(look_angle_deg))
    look = float(g.geometry.look_angle_deg)
    if look >= 90.0:
        raise SensorQualityError(f"the target is on the horizon: ground range {gr:g} m at altitude {h:g} m is a look "
                                 f"angle of {look:.6g} deg from nadir (the model needs < 90)")
    fp = footprint(camera, h, look)
    if target is None:
        return PointResult(camera, None, criteria, g, math.nan, {}, fp)
    n = float(cycles(target.critical_dimension_m, g.avg_m))
    chk.finite_result("cycles N", n, positive=True)
    probs = {} if criteria is None else {
        t: float(criteria.probability(t, g.avg_m, target.critical_dimension_m)) for t in criteria.tasks}
    chk.finite_result("probability", list(probs.values()))
    return PointResult(camera, target, criteria, g, n, probs, fp)
