"""./rpa with and without a ROS 2 Jazzy underlay: which venv and which pip set it would build.

``./rpa doctor`` prints the set-up plan without building anything; these tests run it against a
FAKE underlay (a temp prefix whose setup.bash sets ROS_DISTRO, AMENT_PREFIX_PATH and a Python path
holding a stand-in rclpy), and read the requirement files the plan names with the same parser pip's
files are checked with (tools/requirement_sets.py).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from requirement_sets import read_requirements  # noqa: E402

ROS_FILE = "requirements-ros.in"


def doctor(env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("ROS_", "AMENT_", "RPA_", "COLCON_")) and k not in {"PYTHONPATH", "CMAKE_PREFIX_PATH"}}
    env.update(env_extra)
    return subprocess.run(["bash", str(ROOT / "rpa"), "doctor"], env=env, capture_output=True, text=True,
                          timeout=60)


def plan(env_extra: dict[str, str]) -> dict[str, str]:
    proc = doctor(env_extra)
    assert proc.returncode == 0, proc.stderr
    return dict(line.split(": ", 1) for line in proc.stdout.splitlines() if ": " in line)


def pip_set(pip_cmd: str) -> tuple[list[str], set[str]]:
    """The requirement files a pip command line names, and the canonical names they require."""
    argv = shlex.split(pip_cmd)
    assert argv[1:4] == ["-m", "pip", "install"], argv
    files = [argv[i + 1] for i, a in enumerate(argv) if a == "-r"]
    assert "-c" in argv and argv[argv.index("-c") + 1] == "constraints.txt", "the pins must still apply"
    names = {canonicalize_name(r.name) for f in files for r in read_requirements(ROOT / f)}
    return files, names


def ros_names() -> set[str]:
    return {canonicalize_name(r.name) for r in read_requirements(ROOT / ROS_FILE)}


@pytest.fixture
def fake_underlay(tmp_path: Path) -> Path:
    """An installed-looking /opt/ros/jazzy: setup.bash and a Python path with an rclpy package."""
    site = tmp_path / "lib" / "python3.12" / "site-packages"
    (site / "rclpy").mkdir(parents=True)
    (site / "rclpy" / "__init__.py").write_text("")
    (tmp_path / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (tmp_path / "setup.bash").write_text(
        "export ROS_DISTRO=jazzy\n"
        f"export AMENT_PREFIX_PATH={tmp_path}${{AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}}\n"
        f"export PYTHONPATH={site}${{PYTHONPATH:+:$PYTHONPATH}}\n")
    return tmp_path


def test_the_split_is_complete():
    ros = read_requirements(ROOT / ROS_FILE)
    assert ros and all(r.name.startswith("ros-jazzy-") for r in ros)
    non_ros = read_requirements(ROOT / "requirements.in")
    assert not [r.name for r in non_ros if r.name.startswith("ros-")], "ROS wheels belong in requirements-ros.in"
    for must in ("numpy", "opencv-python-headless", "pymavlink", "rosbags", "torch", "colcon-common-extensions"):
        assert must in {canonicalize_name(r.name) for r in non_ros}


def test_without_underlay_pypi_installs_both_sets(tmp_path: Path):
    p = plan({"RPA_ROS_PREFIX": str(tmp_path / "none")})
    assert p["mode"] == "pypi"
    assert p["underlay"].startswith("none")
    assert "--system-site-packages" not in p["venv"]
    files, names = pip_set(p["pip"])
    assert files == ["requirements.in", ROS_FILE]
    assert ros_names() <= names


def test_installed_underlay_is_sourced_and_pip_skips_ros(fake_underlay: Path, tmp_path: Path):
    p = plan({"RPA_ROS_PREFIX": str(fake_underlay)})
    assert p["mode"] == "underlay"
    assert p["underlay"] == f"{fake_underlay}/setup.bash (ROS_DISTRO=jazzy)"
    assert str(fake_underlay) in p["ament_prefix_path"].split(":"), "setup.bash was not sourced"
    # the underlay's Python path is what the venv's interpreter sees (system site packages + PYTHONPATH)
    assert p["rclpy"] == str(fake_underlay / "lib/python3.12/site-packages/rclpy/__init__.py")
    venv = shlex.split(p["venv"])
    assert venv[1:3] == ["-m", "venv"] and "--system-site-packages" in venv
    files, names = pip_set(p["pip"])
    assert files == ["requirements.in"]
    assert not {n for n in names if n.startswith("ros-")}
    assert not names & ros_names()
    # nothing but the ROS part is dropped: the two plans differ by exactly requirements-ros.in
    _, all_names = pip_set(plan({"RPA_ROS_PREFIX": str(tmp_path / "none")})["pip"])
    assert all_names - names == ros_names()


def test_an_already_sourced_jazzy_environment_counts(tmp_path: Path):
    p = plan({"RPA_ROS_PREFIX": str(tmp_path / "none"), "ROS_DISTRO": "jazzy", "AMENT_PREFIX_PATH": "/x/jazzy"})
    assert p["mode"] == "underlay"
    assert p["underlay"] == "sourced (ROS_DISTRO=jazzy)"
    assert "--system-site-packages" in p["venv"]
    assert pip_set(p["pip"])[0] == ["requirements.in"]


def test_rpa_underlay_none_forces_pypi(fake_underlay: Path):
    p = plan({"RPA_ROS_PREFIX": str(fake_underlay), "RPA_UNDERLAY": "none"})
    assert p["mode"] == "pypi"
    assert pip_set(p["pip"])[0] == ["requirements.in", ROS_FILE]


@pytest.mark.parametrize("how", ["sourced", "installed"])
def test_another_distro_is_refused_in_one_line(how: str, tmp_path: Path):
    if how == "sourced":
        env = {"RPA_ROS_PREFIX": str(tmp_path / "none"), "ROS_DISTRO": "humble", "AMENT_PREFIX_PATH": "/opt/ros/humble"}
    else:
        (tmp_path / "setup.bash").write_text("export ROS_DISTRO=humble\nexport AMENT_PREFIX_PATH=/opt/ros/humble\n")
        env = {"RPA_ROS_PREFIX": str(tmp_path)}
    proc = doctor(env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "humble" in lines[0] and "jazzy" in lines[0], proc.stderr
    assert "mode:" not in proc.stdout


VENDORED = ("tf2_msgs", "vision_msgs")


def _colcon_packages(base_paths: list[str]) -> set[str]:
    """The package names colcon discovers in those base paths (colcon list, as ./rpa's build does)."""
    colcon = Path(sys.executable).with_name("colcon")
    proc = subprocess.run([str(colcon), "--log-base", "/dev/null", "list", "--names-only", "--base-paths", *base_paths],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return set(proc.stdout.split())


@pytest.mark.parametrize("underlay_has", [(), VENDORED])
def test_vendored_interfaces_build_only_without_an_underlay_that_has_them(fake_underlay: Path, underlay_has):
    """With apt's tf2_msgs and vision_msgs in the underlay (its ament index) nothing vendored is built;
    without them both are; and colcon finds exactly that set."""
    index = fake_underlay / "share" / "ament_index" / "resource_index" / "packages"
    for pkg in underlay_has:
        (index / pkg).touch()
    p = plan({"RPA_ROS_PREFIX": str(fake_underlay)})
    built = p["vendored interfaces built here"].split()
    assert sorted(built) == sorted(set(VENDORED) - set(underlay_has))
    assert sorted(p["vendored interfaces from the underlay"].split()) == sorted(underlay_has)
    found = _colcon_packages(["src", *(f"src/vendor_interfaces/{b}" for b in built)])
    assert found & set(VENDORED) == set(built)
    assert {"rpa_vps", "rpa_cnn", "rpa_interfaces"} <= found


def test_rosdep_sees_tf2_msgs_and_vision_msgs_as_dependencies():
    """rosdep's `--from-paths src --ignore-src` crawls src with catkin_pkg (honouring COLCON_IGNORE): the
    vendored copies are not source packages to it, so it installs apt's for the packages that need them."""
    from catkin_pkg.packages import find_packages

    found = {pkg.name: pkg for pkg in find_packages(str(ROOT / "src")).values()}
    assert not set(VENDORED) & set(found)
    wanted = {d.name for pkg in found.values() for d in (*pkg.exec_depends, *pkg.build_depends, *pkg.test_depends)}
    assert set(VENDORED) <= wanted
