"""Johnson criteria: cycles on target and the probability of a task (thesis Eqs 4.5, 4.7, 4.8).

- Eq 4.5  d_c = sqrt(H_tgt W_tgt)            (critical dimension of the target)
- Eq 4.7  N = d_c / (2 GSD_avg)              (cycles across the target)
- Eq 4.8  P(N) = (N/N50)^E / (1 + (N/N50)^E), E = 2.7 + 0.7 (N/N50)

Three named criteria sets:

- ``thesis``  (the default, thesis Table 4.2): N50 detection 0.75, recognition 3.0, identification 6.0.
- ``johnson`` (Johnson's original 1958 values): 1.0, 4.0, 6.4.
- ``dori``    (EN 62676-4 for CCTV): a pixel density of 25 / 62 / 125 / 250 px/m for detection /
  observation / recognition / identification. The standard gives thresholds, not a probability
  curve, so its "probability" is 1 where the density 1 / GSD_avg meets the threshold and 0 elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from rpa_sensor_quality import errors as chk
from rpa_sensor_quality.errors import SensorQualityError

MAX_TASKS = 32  # tasks per request, a guard against a runaway request (each costs a pass over the grid)
JOHNSON = "johnson"  # kind: probability from cycles through Eq 4.8
DORI = "dori"  # kind: pass/fail on pixel density


@dataclass(frozen=True)
class Target:
    """A target's height and width (any orientation); d_c is their geometric mean (Eq 4.5)."""

    height_m: float
    width_m: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "height_m", chk.size_m("target height_m", self.height_m))
        object.__setattr__(self, "width_m", chk.size_m("target width_m", self.width_m))

    @property
    def critical_dimension_m(self) -> float:
        return critical_dimension(self.height_m, self.width_m)


TARGETS: dict[str, Target] = {
    # Thesis ch. 4 worked example: a Least Sandpiper (Calidris minutilla), 78 mm x 31 mm.
    "least_sandpiper": Target(0.078, 0.031, "least_sandpiper"),
}


def critical_dimension(height_m: float, width_m: float) -> float:
    """Eq 4.5."""
    return math.sqrt(chk.size_m("target height_m", height_m) * chk.size_m("target width_m", width_m))


def cycles(critical_dimension_m: float, gsd_avg_m: object) -> np.ndarray:
    """Eq 4.7: the number of cycles (line pairs, 2 pixels each) across the target."""
    return critical_dimension_m / (2.0 * np.asarray(gsd_avg_m, dtype=np.float64))


def johnson_probability(n_cycles: object, n50: float) -> np.ndarray:
    """Eq 4.8, evaluated as 1 / (1 + exp(-E ln x)) with x = N / N50 (no overflow for any N >= 0)."""
    x = np.asarray(n_cycles, dtype=np.float64) / n50
    with np.errstate(divide="ignore", over="ignore"):
        z = (2.7 + 0.7 * x) * np.log(x)
        return 1.0 / (1.0 + np.exp(-z))


def required_ratio(p: float) -> float:
    """The x = N / N50 at which Eq 4.8 equals ``p`` (the curve rises monotonically in x).

    Solves (2.7 + 0.7 x) ln x = ln(p / (1 - p)) by bisection on ln x to machine precision.
    """
    p = chk.probability("required_probability", p)
    target = math.log(p / (1.0 - p))
    lo, hi = -60.0, 10.0  # ln x: P(e^-60) ~ 1e-70, P(e^10) ~ 1
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (2.7 + 0.7 * math.exp(mid)) * mid < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return math.exp(0.5 * (lo + hi))


@dataclass(frozen=True)
class Criteria:
    """A named set of task thresholds: N50 in cycles (Johnson kind) or pixel density in px/m (DORI kind)."""

    name: str
    kind: str
    thresholds: Mapping[str, float] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in (JOHNSON, DORI):
            raise SensorQualityError(f"criteria kind must be '{JOHNSON}' or '{DORI}', got {self.kind!r}")
        if not self.thresholds:
            raise SensorQualityError(f"criteria '{self.name}' has no tasks")
        clean = {}
        for task, value in self.thresholds.items():
            if not isinstance(task, str) or not task.strip():
                raise SensorQualityError(f"task names must be non-empty strings, got {task!r}")
            if len(task) > chk.MAX_TASK_NAME:
                raise SensorQualityError(f"task names are at most {chk.MAX_TASK_NAME} characters, got one of "
                                         f"{len(task)} ({task[:20]!r}...)")
            clean[task] = chk.threshold(f"threshold of task '{task}'", value)
        object.__setattr__(self, "thresholds", clean)

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(self.thresholds)

    @property
    def unit(self) -> str:
        return "cycles" if self.kind == JOHNSON else "px/m"

    def threshold(self, task: str) -> float:
        try:
            return self.thresholds[task]
        except KeyError:
            raise SensorQualityError(
                f"unknown task '{task}' for criteria '{self.name}' (tasks: {', '.join(self.tasks)})") from None

    def probability(self, task: str, gsd_avg_m: object, critical_dimension_m: float) -> np.ndarray:
        """P(task) at the given GSD_avg for a target of critical dimension d_c."""
        t = self.threshold(task)
        g = np.asarray(gsd_avg_m, dtype=np.float64)
        if self.kind == JOHNSON:
            return johnson_probability(cycles(critical_dimension_m, g), t)
        return (1.0 / g >= t).astype(np.float64)

    def max_gsd_m(self, task: str, required_probability: float, critical_dimension_m: float) -> float:
        """The largest GSD_avg at which P(task) >= ``required_probability`` (P falls as GSD grows)."""
        t = self.threshold(task)
        p = chk.probability("required_probability", required_probability)
        if self.kind == JOHNSON:
            return critical_dimension_m / (2.0 * t * required_ratio(p))
        return 1.0 / t

    def select(self, tasks: Sequence[str] = (), thresholds: Sequence[float] = (),
               max_tasks: int = MAX_TASKS) -> Criteria:
        """A copy restricted to ``tasks`` (all when empty), with custom ``thresholds`` if given.

        Custom thresholds (one per task, same order) may name tasks the set does not have.
        More than ``max_tasks`` tasks or thresholds are refused before any of them is looked at.
        """
        check_task_count(len(tasks), max_tasks)
        check_task_count(len(thresholds), max_tasks, "custom thresholds (n50)")
        tasks = tuple(tasks)
        if len(set(tasks)) != len(tasks):
            raise SensorQualityError(f"tasks are repeated: {', '.join(tasks)}")
        if thresholds:
            if not tasks:
                raise SensorQualityError("custom thresholds (n50) need the tasks they belong to")
            if len(thresholds) != len(tasks):
                raise SensorQualityError(
                    f"got {len(thresholds)} custom thresholds (n50) for {len(tasks)} tasks; give one per task")
            return Criteria(self.name + " (custom)", self.kind, dict(zip(tasks, thresholds, strict=True)),
                            self.description)
        if not tasks:
            return self
        return Criteria(self.name, self.kind, {t: self.threshold(t) for t in tasks}, self.description)


CRITERIA: dict[str, Criteria] = {
    "thesis": Criteria("thesis", JOHNSON, {"detection": 0.75, "recognition": 3.0, "identification": 6.0},
                       "thesis Table 4.2, N50 in cycles"),
    "johnson": Criteria("johnson", JOHNSON, {"detection": 1.0, "recognition": 4.0, "identification": 6.4},
                        "Johnson (1958) original N50 in cycles"),
    "dori": Criteria("dori", DORI, {"detection": 25.0, "observation": 62.0, "recognition": 125.0,
                                    "identification": 250.0},
                     "EN 62676-4 DORI pixel densities in px/m (pass/fail)"),
}
DEFAULT_CRITERIA = "thesis"


def get_criteria(name: str = "", tasks: Sequence[str] = (), thresholds: Sequence[float] = (),
                 max_tasks: int = MAX_TASKS) -> Criteria:
    """A named criteria set ("" -> thesis), optionally restricted to tasks, with custom thresholds."""
    key = (name or DEFAULT_CRITERIA).strip().lower()
    if key not in CRITERIA:
        raise SensorQualityError(f"unknown criteria '{str(name)[:40]}' (known: {', '.join(CRITERIA)})")
    return CRITERIA[key].select(tasks, thresholds, max_tasks)


def check_task_count(n: int, max_tasks: int, what: str = "tasks") -> None:
    """Refuse a request for more than ``max_tasks`` tasks (the work of a request grows with them)."""
    if n > max_tasks:
        raise SensorQualityError(f"{n} {what} requested; at most {max_tasks} per request")
