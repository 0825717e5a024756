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

Measured sets: ``cnn:<model>`` names a criteria file ``<model>.yaml`` (or ``.yml`` / ``.json``)
found in the folders of the ``RPA_CRITERIA_PATH`` environment variable (``os.pathsep``
separated), then in ``$XDG_DATA_HOME/rpa_vision/criteria`` (``~/.local/share/...``). rpa_cnn's
``n50`` writes them: the N50 a trained model needs per task, with its provenance. They load
like the shipped sets, so the node, the CLI and the envelope take them by name. A file path
(``.yaml`` / ``.yml`` / ``.json``) is accepted by :func:`resolve_criteria` (the CLI), never by
the node.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rpa_common.errors import read_user_file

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
    provenance: Mapping[str, object] = field(default_factory=dict)  # measured sets: model, data, date, fit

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
                            self.description, self.provenance)
        if not tasks:
            return self
        return Criteria(self.name, self.kind, {t: self.threshold(t) for t in tasks}, self.description,
                        self.provenance)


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


CNN_PREFIX = "cnn:"
CRITERIA_PATH_ENV = "RPA_CRITERIA_PATH"
CRITERIA_SUFFIXES = (".yaml", ".yml", ".json")
CRITERIA_FILE_KEYS = frozenset({"name", "kind", "description", "thresholds", "provenance"})
MAX_CRITERIA_FILE_BYTES = 1_000_000
_MODEL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def criteria_dirs() -> list[Path]:
    """Where ``cnn:<model>`` sets are looked for: $RPA_CRITERIA_PATH's folders, then the user data folder."""
    dirs = [Path(d).expanduser() for d in os.environ.get(CRITERIA_PATH_ENV, "").split(os.pathsep) if d.strip()]
    data_home = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return [*dirs, Path(data_home) / "rpa_vision" / "criteria"]


def check_model_name(model: str) -> str:
    """The ``<model>`` of ``cnn:<model>``: letters, digits, ``_ . -``, at most 64, no path separators."""
    if not isinstance(model, str) or not _MODEL_NAME.fullmatch(model):
        raise SensorQualityError(f"a measured criteria name is '{CNN_PREFIX}<model>' with <model> of letters, "
                                 f"digits, '_', '.', '-' (at most 64, starting with a letter or digit), "
                                 f"got {str(model)[:70]!r}")
    return model


def criteria_from_dict(d: object, where: str = "criteria") -> Criteria:
    """A Criteria from the mapping a criteria file holds (unknown keys are errors, not ignored)."""
    if not isinstance(d, dict):
        raise SensorQualityError(f"{where}: expected a mapping with name, kind and thresholds")
    unknown = sorted(set(map(str, d)) - CRITERIA_FILE_KEYS)
    if unknown:
        raise SensorQualityError(f"{where}: unknown key(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(CRITERIA_FILE_KEYS))}")
    for key in ("name", "kind", "thresholds"):
        if key not in d:
            raise SensorQualityError(f"{where}: missing {key!r}")
    if not isinstance(d["name"], str) or not d["name"].strip():
        raise SensorQualityError(f"{where}: name must be a non-empty string")
    if not isinstance(d["thresholds"], dict):
        raise SensorQualityError(f"{where}: thresholds must map task names to numbers")
    prov = d.get("provenance") or {}
    if not isinstance(prov, dict):
        raise SensorQualityError(f"{where}: provenance must be a mapping")
    return Criteria(d["name"].strip(), str(d["kind"]), d["thresholds"], str(d.get("description") or ""), prov)


def load_criteria_file(path: str | os.PathLike) -> Criteria:
    """Read a criteria file (YAML or JSON) as written by rpa_cnn's ``n50``."""
    p = Path(path).expanduser()
    if p.suffix.lower() not in CRITERIA_SUFFIXES:
        raise SensorQualityError(f"criteria file must end in {', '.join(CRITERIA_SUFFIXES)}, got {p.name}")
    text = read_user_file(p, "criteria file", SensorQualityError, max_bytes=MAX_CRITERIA_FILE_BYTES)
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:  # any parse error is the file's fault
        raise SensorQualityError(f"criteria file {p}: cannot parse it ({str(exc).splitlines()[0][:200]})") from None
    return criteria_from_dict(data, f"criteria file {p}")


def find_measured(name: str) -> Criteria:
    """The ``cnn:<model>`` set from the first criteria folder that has ``<model>.yaml|.yml|.json``."""
    model = check_model_name(name[len(CNN_PREFIX):])
    dirs = criteria_dirs()
    for d in dirs:
        for suffix in CRITERIA_SUFFIXES:
            f = d / f"{model}{suffix}"
            if f.is_file():
                crit = load_criteria_file(f)
                if crit.name.lower() != name.lower():
                    raise SensorQualityError(f"criteria file {f} holds the set '{crit.name[:70]}', not '{name}'")
                return crit
    raise SensorQualityError(f"no measured criteria '{name}': no {model}.yaml/.yml/.json in "
                             + ", ".join(str(d) for d in dirs) + f" (set {CRITERIA_PATH_ENV}, or run rpa_cnn's "
                             "n50 with --install)")


def measured_names() -> list[str]:
    """The ``cnn:<model>`` sets present in the criteria folders (for messages and listings)."""
    names: list[str] = []
    for d in criteria_dirs():
        if d.is_dir():
            for f in sorted(d.iterdir()):
                if f.suffix.lower() in CRITERIA_SUFFIXES and _MODEL_NAME.fullmatch(f.stem):
                    n = CNN_PREFIX + f.stem
                    if n not in names:
                        names.append(n)
    return names


def get_criteria(name: str = "", tasks: Sequence[str] = (), thresholds: Sequence[float] = (),
                 max_tasks: int = MAX_TASKS) -> Criteria:
    """A named criteria set ("" -> thesis; ``cnn:<model>`` from the criteria folders), optionally
    restricted to tasks, with custom thresholds."""
    key = (name or DEFAULT_CRITERIA).strip()
    if key.lower().startswith(CNN_PREFIX):
        return find_measured(key).select(tasks, thresholds, max_tasks)
    key = key.lower()
    if key not in CRITERIA:
        raise SensorQualityError(f"unknown criteria '{str(name)[:40]}' (known: {', '.join(CRITERIA)}, or "
                                 f"'{CNN_PREFIX}<model>' measured by rpa_cnn's n50)")
    return CRITERIA[key].select(tasks, thresholds, max_tasks)


def resolve_criteria(name_or_path: str, tasks: Sequence[str] = (), thresholds: Sequence[float] = (),
                     max_tasks: int = MAX_TASKS) -> Criteria:
    """:func:`get_criteria`, or a criteria file when the value ends in .yaml/.yml/.json (CLI use)."""
    if str(name_or_path).lower().endswith(CRITERIA_SUFFIXES):
        return load_criteria_file(name_or_path).select(tasks, thresholds, max_tasks)
    return get_criteria(name_or_path, tasks, thresholds, max_tasks)


def check_task_count(n: int, max_tasks: int, what: str = "tasks") -> None:
    """Refuse a request for more than ``max_tasks`` tasks (the work of a request grows with them)."""
    if n > max_tasks:
        raise SensorQualityError(f"{n} {what} requested; at most {max_tasks} per request")
