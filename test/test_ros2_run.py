"""Every executable the packages declare resolves the way ``ros2 run`` resolves it, and starts.

Declared = the ``console_scripts`` of each ament_python package's setup.py (read
with ``ast``, not imported). Resolved = package prefix from the ament index, then
``lib/<pkg>/<exe>``. Started = ``--help`` exits 0 quickly and prints a usage line.
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest
from rpa_common.errors import UserError
from rpa_common.ros2run import list_executables, resolve_executable

ROOT = Path(__file__).resolve().parents[1]


def declared_executables() -> list[tuple[str, str]]:
    out = []
    for setup in sorted(ROOT.glob("src/*/setup.py")):
        tree = ast.parse(setup.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Dict):
                for k, v in zip(node.keys, node.values, strict=True):
                    if isinstance(k, ast.Constant) and k.value == "console_scripts":
                        for elt in v.elts:
                            out.append((setup.parent.name, elt.value.split("=")[0].strip()))
    return out


DECLARED = declared_executables()


def test_packages_declare_the_user_visible_executables():
    names = {exe for _, exe in DECLARED}
    assert {"camera_node", "vps_node"} <= names


@pytest.mark.parametrize(("package", "executable"), DECLARED, ids=[f"{p}/{e}" for p, e in DECLARED])
def test_ros2_run_resolves_and_starts(package: str, executable: str):
    path = resolve_executable(package, executable)
    assert path.parent == Path(path.parents[2]) / "lib" / package
    assert executable in list_executables(package)
    proc = subprocess.run([str(path), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "usage" in proc.stdout.lower()


def test_unknown_package_and_executable_are_one_line_errors():
    with pytest.raises(UserError, match="package 'no_such_pkg' not found"):
        resolve_executable("no_such_pkg", "x")
    with pytest.raises(UserError, match="no executable 'nope' in package 'rpa_vps'"):
        resolve_executable("rpa_vps", "nope")


def test_rpa_run_cli_reports_a_missing_executable_without_traceback():
    proc = subprocess.run(["python", "-m", "rpa_common.ros2run", "rpa_vps", "nope"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert "Traceback" not in proc.stderr
