"""The two requirement sets ``./rpa`` installs, read from the files that define them.

``requirements.in`` holds what is not ROS, ``requirements-ros.in`` the ``ros-jazzy-*`` wheels that
only the PyPI path installs (an apt underlay provides ROS itself); ``constraints.txt`` pins both.
``non_ros_pins`` is the pinned closure of ``requirements.in`` in an installed environment: the set
that pip still installs on top of an underlay.
"""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
NON_ROS = "requirements.in"
ROS = "requirements-ros.in"
CONSTRAINTS = "constraints.txt"


def read_requirements(path: Path) -> list[Requirement]:
    """The requirements of one pip requirements file (comments dropped, ``-r`` files followed)."""
    out: list[Requirement] = []
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.split(" #", 1)[0].strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(("-r ", "--requirement ")):
            out += read_requirements(path.parent / line.split(None, 1)[1])
            continue
        if line.startswith("-"):
            raise ValueError(f"{path}: option lines other than -r are not expected: {line!r}")
        out.append(Requirement(line))
    return out


def applies(req: Requirement, extra: str = "") -> bool:
    """Whether ``req``'s environment marker holds here (``extra`` as pip evaluates it)."""
    if req.marker is None:
        return True
    return req.marker.evaluate({**default_environment(), "extra": extra})


def pins(path: Path) -> dict[str, tuple[str, str]]:
    """``canonical name -> (name, version)`` of every ``name==version`` line of a constraints file."""
    out: dict[str, tuple[str, str]] = {}
    for req in read_requirements(path):
        spec = [s for s in req.specifier if s.operator == "=="]
        if spec:
            out[canonicalize_name(req.name)] = (req.name, spec[0].version)
    return out


def closure(reqs: list[Requirement]) -> set[str]:
    """Canonical names of ``reqs`` and everything they require, transitively, as installed here."""
    seen: set[str] = set()
    todo = [(r, "") for r in reqs]
    while todo:
        req, extra = todo.pop()
        if not applies(req, extra):
            continue
        name = canonicalize_name(req.name)
        extras = sorted(req.extras)
        key_new = name not in seen
        seen.add(name)
        if not key_new and not extras:
            continue
        try:
            requires = md.requires(req.name) or []
        except md.PackageNotFoundError as exc:
            raise ValueError(f"{req.name} is required but not installed in this environment") from exc
        for child in requires:
            r = Requirement(child)
            if r.marker is None or applies(r):
                todo.append((r, ""))
            else:
                todo += [(r, e) for e in extras if applies(r, e)]
    return seen


def non_ros_pins(root: Path = ROOT) -> list[tuple[str, str]]:
    """``(name, version)`` of every pinned package that the non-ROS set needs (sorted by name)."""
    pinned = pins(root / CONSTRAINTS)
    need = closure(read_requirements(root / NON_ROS))
    return sorted((pinned[n] for n in need if n in pinned), key=lambda p: p[0].lower())


def ros_only_pins(root: Path = ROOT) -> list[tuple[str, str]]:
    """``(name, version)`` of the pinned packages that only the ROS set needs."""
    pinned = pins(root / CONSTRAINTS)
    non_ros = {canonicalize_name(n) for n, _ in non_ros_pins(root)}
    return sorted((v for k, v in pinned.items() if k not in non_ros), key=lambda p: p[0].lower())
