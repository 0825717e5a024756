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


def _rpa(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(ROOT / "rpa"), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_rpa_run_and_exec_work_in_the_callers_folder(tmp_path: Path):
    """From a folder outside the repository, ``./rpa run`` and ``./rpa exec`` resolve relative paths and
    write relative outputs there (``./rpa`` itself works in the repository to build)."""
    here = tmp_path / "flights"
    here.mkdir()
    assert not here.resolve().is_relative_to(ROOT)
    proc = _rpa(here, "exec", "python", "-c", "import os, pathlib; print(os.getcwd()); "
                "pathlib.Path('runs/cnn_x').mkdir(parents=True)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(here)
    assert (here / "runs" / "cnn_x").is_dir() and not (ROOT / "runs" / "cnn_x").exists()
    # a relative bring-up file, as the user typed it
    (here / "one.yaml").write_text("processes:\n  - {name: mon, package: rpa_vision_bringup, "
                                   "executable: flight_monitor}\n")
    proc = _rpa(here, "run", "rpa_vision_bringup", "bringup", "one.yaml", "--check")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("mon: ") and "flight_monitor" in proc.stdout
    # the example: a relative dataset folder is found (and refused for what it holds, not as missing)
    (here / "bad" / "oneclass" / "cat").mkdir(parents=True)
    proc = _rpa(here, "run", "rpa_cnn", "train", "bad/oneclass")
    assert proc.returncode == 2
    assert "contain no images" in proc.stderr and "does not exist" not in proc.stderr, proc.stderr


def test_runs_is_ignored_by_git():
    proc = subprocess.run(["git", "check-ignore", "-q", "runs/cnn_20260101-000000/model.onnx"], cwd=ROOT)
    assert proc.returncode == 0
