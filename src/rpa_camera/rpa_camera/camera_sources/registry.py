"""Camera sources that other packages register with camera_node, by name (e.g. ``source:=sim``).

A package registers its sources in the ament index: it installs the file
``share/ament_index/resource_index/rpa_camera__camera_sources/<package>``, one source a line::

    sim = rpa_sim.camera_source:SimSource

(``#`` starts a comment). ``rpa_camera`` imports none of them: :func:`registered_sources` reads
the index (``AMENT_PREFIX_PATH``) and :func:`load_source` imports the named module only when that
source is opened. This is how camera_node keeps ``source:=sim`` without carrying the simulator:
where ``rpa_sim`` is not installed (on the aircraft), ``sim`` is not a source and says so.

A registered source is a :class:`~rpa_camera.camera_sources.base.CameraSource` class built as
``cls(fps=..., output=OutputFormat, on_event=..., **options)``. It may declare its node parameters
in ``cls.PARAMETERS`` (:class:`rpa_common.params.Param` and ``Renamed`` entries; camera_node
declares them and hands those prefixed ``<name>_`` to the source without the prefix, the others as
they are) and say ``cls.has_ground_truth = True`` when its frames carry ``ground_truth``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from rpa_camera.errors import CameraSourceError

RESOURCE_TYPE = "rpa_camera__camera_sources"


@dataclass(frozen=True)
class RegisteredSource:
    name: str
    target: str
    """``module:attribute``"""
    package: str
    """the package whose ament index resource registered it"""


def parse_resource(package: str, text: str) -> list[RegisteredSource]:
    """The sources one package's resource file registers (raises CameraSourceError on a bad line)."""
    out = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, eq, target = (s.strip() for s in line.partition("="))
        module, colon, attr = target.partition(":")
        if not (eq and colon and name and module and attr) or not name.isidentifier():
            raise CameraSourceError(f"{RESOURCE_TYPE}/{package} line {n}: expected 'name = module:Class', "
                                    f"got {raw.strip()!r}")
        out.append(RegisteredSource(name.lower(), target, package))
    return out


def registered_sources() -> dict[str, RegisteredSource]:
    """``{name: RegisteredSource}`` of every source in the ament index (empty without one)."""
    try:
        from ament_index_python.resources import get_resource, get_resources
    except ImportError:  # not a ROS environment: no registered sources
        return {}
    found: dict[str, RegisteredSource] = {}
    for package in sorted(get_resources(RESOURCE_TYPE)):
        text, _prefix = get_resource(RESOURCE_TYPE, package)
        for src in parse_resource(package, text):
            if src.name in found and found[src.name].target != src.target:
                raise CameraSourceError(f"camera source '{src.name}' is registered twice: by "
                                        f"{found[src.name].package} ({found[src.name].target}) and by "
                                        f"{package} ({src.target})")
            found.setdefault(src.name, src)
    return found


def load_source(src: RegisteredSource) -> type:
    """Import and return the class a registered source names (CameraSourceError when it cannot)."""
    module, _, attr = src.target.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise CameraSourceError(f"camera source '{src.name}' (registered by {src.package} as {src.target}) "
                                f"cannot be loaded: {exc}") from None
    return cls
