"""Simulation has one home, rpa_sim (issue 25): what goes on the aircraft carries no stand-in for the world.

Two rules, read from the source with ``ast`` (lazy imports inside functions included):

1. no production package (every package under ``src/`` but rpa_sim: its modules, its tests, its
   setup.py) imports ``rpa_sim``: rpa_sim depends on them, so an import back would be a circle (and a
   test_depend one a colcon dependency cycle);
2. no production package defines sim code: no module or folder of its Python package named ``sim``,
   ``sim_*``, ``*_sim`` or ``*sitl*``, and no class named like a stand-in (``Sim*``, ``*Renderer``,
   ``*Trajectory``, ``Sitl*``, ``AutopilotPeer``, ``*StandIn``).

The checkers take the workspace root, so the tests below also point them at a copy of the layout
before the move (a camera package with ``sim/renderer.py`` and a lazy ``import rpa_sim``), which they
must refuse.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM_PACKAGE = "rpa_sim"
SIM_MODULE = re.compile(r"^(sim|sim_\w+|\w+_sim|\w*sitl\w*)$", re.IGNORECASE)
SIM_CLASS = re.compile(r"^Sim[A-Z_]\w*$|^\w*Renderer$|^\w*Trajectory$|^Sitl\w*$|^\w+Sitl$|^AutopilotPeer$|^\w*StandIn$")
IMPORTERS = {"import_module", "__import__"}


def production_packages(root: Path) -> dict[str, Path]:
    """``{name: folder}`` of every Python package under ``root/src`` but rpa_sim."""
    out = {}
    for xml in sorted(root.glob("src/**/package.xml")):
        name = ET.parse(xml).getroot().findtext("name")
        if name != SIM_PACKAGE and (xml.parent / "setup.py").exists():
            out[name] = xml.parent
    return out


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` for every absolute import in ``path``, at any depth, and every
    ``importlib.import_module("...")`` / ``__import__("...")`` with a literal name."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if name in IMPORTERS:
                found.append((node.lineno, node.args[0].value))
    return found


def sim_imports(root: Path) -> list[str]:
    """``file:line: module`` for each import of rpa_sim by a production package."""
    bad = []
    for pkg_dir in production_packages(root).values():
        for f in sorted(pkg_dir.rglob("*.py")):
            for line, mod in imported_modules(f):
                if mod.split(".")[0] == SIM_PACKAGE:
                    bad.append(f"{f.relative_to(root)}:{line}: imports {mod}")
    return bad


def sim_definitions(root: Path) -> list[str]:
    """``file[:line]: why`` for each module path or class of a production package that is sim code."""
    bad = []
    for name, pkg_dir in production_packages(root).items():
        code = pkg_dir / name
        for f in sorted(code.rglob("*.py")):
            rel = f.relative_to(pkg_dir)
            parts = [*rel.parts[:-1], f.stem]
            hits = [p for p in parts if SIM_MODULE.match(p)]
            if hits:
                bad.append(f"{f.relative_to(root)}: module path names sim code ({', '.join(hits)})")
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"), str(f))):
                if isinstance(node, ast.ClassDef) and SIM_CLASS.match(node.name):
                    bad.append(f"{f.relative_to(root)}:{node.lineno}: defines class {node.name}")
    return bad


def test_no_production_package_imports_rpa_sim():
    pkgs = production_packages(ROOT)
    assert {"rpa_camera", "rpa_vps", "rpa_mavlink_bridge", "rpa_common", "rpa_vision_bringup"} <= set(pkgs)
    assert SIM_PACKAGE not in pkgs and (ROOT / "src" / SIM_PACKAGE / "package.xml").exists()
    bad = sim_imports(ROOT)
    assert not bad, "production packages must not import rpa_sim (it is the world's, not the aircraft's):\n" \
        + "\n".join(bad)


def test_no_sim_code_outside_rpa_sim():
    bad = sim_definitions(ROOT)
    assert not bad, "sim code belongs in src/rpa_sim:\n" + "\n".join(bad)


def test_rpa_sim_holds_what_the_rules_look_for():
    """The rules name what rpa_sim really holds (so a rename there does not make them toothless)."""
    sim = ROOT / "src" / SIM_PACKAGE / SIM_PACKAGE
    classes = {n.name for f in sim.rglob("*.py") for n in ast.walk(ast.parse(f.read_text(encoding="utf-8")))
               if isinstance(n, ast.ClassDef)}
    for cls in ("Renderer", "SimCamera", "SimSource", "WaypointTrajectory", "AutopilotPeer"):
        assert cls in classes and SIM_CLASS.match(cls), cls
    assert SIM_MODULE.match("sim_autopilot") and SIM_MODULE.match("sim_flight") and SIM_MODULE.match("sitl")


def _old_layout(root: Path) -> None:
    """A miniature of the layout before issue 25, in ``root``."""
    cam = root / "src" / "rpa_camera"
    (cam / "rpa_camera" / "sim").mkdir(parents=True)
    (cam / "rpa_camera" / "camera_sources").mkdir()
    (cam / "test").mkdir()
    (cam / "package.xml").write_text("<package><name>rpa_camera</name></package>")
    (cam / "setup.py").write_text("")
    (cam / "rpa_camera" / "sim" / "__init__.py").write_text("")
    (cam / "rpa_camera" / "sim" / "renderer.py").write_text("class Renderer:\n    pass\n")
    (cam / "rpa_camera" / "camera_sources" / "sim.py").write_text("class SimSource:\n    pass\n")
    (cam / "rpa_camera" / "camera_node.py").write_text(
        "def open_sim():\n    from rpa_sim.camera_source import SimSource\n    return SimSource\n")
    (cam / "test" / "test_x.py").write_text("import importlib\nm = importlib.import_module('rpa_sim.render')\n")
    bridge = root / "src" / "rpa_mavlink_bridge"
    (bridge / "rpa_mavlink_bridge").mkdir(parents=True)
    (bridge / "package.xml").write_text("<package><name>rpa_mavlink_bridge</name></package>")
    (bridge / "setup.py").write_text("")
    (bridge / "rpa_mavlink_bridge" / "peer.py").write_text("class AutopilotPeer:\n    pass\n")
    (bridge / "rpa_mavlink_bridge" / "link.py").write_text("class Link:\n    pass\nimport rpa_simple\n")
    sim = root / "src" / "rpa_sim"
    (sim / "rpa_sim").mkdir(parents=True)
    (sim / "package.xml").write_text("<package><name>rpa_sim</name></package>")
    (sim / "setup.py").write_text("")
    (sim / "rpa_sim" / "renderer.py").write_text("import rpa_sim\nclass Renderer:\n    pass\n")


def test_the_rules_refuse_the_old_layout(tmp_path):
    _old_layout(tmp_path)
    assert sim_imports(tmp_path) == [
        "src/rpa_camera/rpa_camera/camera_node.py:2: imports rpa_sim.camera_source",
        "src/rpa_camera/test/test_x.py:2: imports rpa_sim.render",
    ]
    assert sim_definitions(tmp_path) == [
        "src/rpa_camera/rpa_camera/camera_sources/sim.py: module path names sim code (sim)",
        "src/rpa_camera/rpa_camera/camera_sources/sim.py:1: defines class SimSource",
        "src/rpa_camera/rpa_camera/sim/__init__.py: module path names sim code (sim)",
        "src/rpa_camera/rpa_camera/sim/renderer.py: module path names sim code (sim)",
        "src/rpa_camera/rpa_camera/sim/renderer.py:1: defines class Renderer",
        "src/rpa_mavlink_bridge/rpa_mavlink_bridge/peer.py:1: defines class AutopilotPeer",
    ]
