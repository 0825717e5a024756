"""Issue 9, sensor quality, through the installed `sensor_quality` executable (a real subprocess):
a user mistake is exit 2 and one line, never a traceback, an out-of-memory kill or a long wait."""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import time

import pytest

MAVIC = ["--camera", "dji_mavic_2_pro"]
BIRD = ["--target", "least_sandpiper"]
MEMORY_LIMIT = 1_500_000_000  # address space of the CLI process: a small board's worth (the fault took 8.8 GB)


def _exe() -> str:
    exe = shutil.which("sensor_quality")
    if exe is None:
        from rpa_common.testing import resolve

        exe = resolve("rpa_sensor_quality", "sensor_quality")
    return exe


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _run(argv: list[str], timeout_s: float = 60.0) -> tuple[subprocess.CompletedProcess, float]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    t0 = time.monotonic()
    try:
        proc = subprocess.run([_exe(), *argv], capture_output=True, text=True, timeout=timeout_s, env=env,
                              preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"sensor_quality {' '.join(argv)} still ran after {timeout_s:.0f} s")
    return proc, time.monotonic() - t0


def _assert_one_line_exit_2(proc: subprocess.CompletedProcess, match: str) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sensor_quality: error: "), proc.stderr
    assert match in lines[0], lines[0]
    assert proc.stdout == ""


def test_the_memory_limit_leaves_room_for_a_normal_envelope():
    proc, _ = _run(["envelope", *MAVIC, *BIRD, "--grid-rows", "0"])
    assert proc.returncode == 0, proc.stderr
    assert "identification" in proc.stdout


def test_huge_altitude_axis_is_refused_fast_in_little_memory():
    # Was: 36 s and 8.8 GB before "exceeds the limit" (here, under the memory limit, a MemoryError traceback).
    proc, dt = _run(["envelope", *MAVIC, *BIRD, "--altitude-m", "1:120:1e9"])
    _assert_one_line_exit_2(proc, "altitude steps 1000000000 exceed the limit")
    assert dt < 20.0  # interpreter start-up on a loaded machine included; the refusal itself takes microseconds


def test_huge_grid_product_is_refused_fast_in_little_memory():
    proc, _ = _run(["envelope", *MAVIC, *BIRD, "--altitude-m", "1:120:3000000", "--ground-range-m", "0:100:3000000"])
    _assert_one_line_exit_2(proc, "exceeds the limit")


@pytest.mark.parametrize("command", [
    ["gsd", "--altitude-m", "5"],
    ["gsd", "--altitude-m", "5", *BIRD],
    ["envelope", *BIRD],
    ["size", "--altitude-m", "5", "--bbox-px", "10", "10"],
], ids=["gsd", "gsd-target", "envelope", "size"])
def test_hfov_1e_300_is_one_line_exit_2(command):
    # Was: a ZeroDivisionError traceback.
    explicit = ["--width-px", "5472", "--height-px", "3648", "--hfov-deg", "1e-300"]
    proc, _ = _run([command[0], *explicit, *command[1:]])
    _assert_one_line_exit_2(proc, "hfov_deg must be at least")


@pytest.mark.parametrize("command", [
    ["gsd", *MAVIC, *BIRD, "--altitude-m", "1e300"],
    ["gsd", *MAVIC, "--altitude-m", "5", "1e300"],
    ["size", *MAVIC, "--altitude-m", "1e300", "--bbox-px", "10", "10"],
    ["envelope", *MAVIC, *BIRD, "--altitude-m", "1:1e300:10"],
], ids=["gsd-target", "gsd", "size", "envelope"])
def test_altitude_1e300_is_one_line_exit_2(command):
    # Was: exit 0 with a GSD of inf.
    proc, _ = _run(command)
    _assert_one_line_exit_2(proc, "must be at most 1e+07 m")


def test_too_many_tasks_is_one_line_exit_2():
    tasks = [f"t{i}" for i in range(1000)]
    proc, _ = _run(["envelope", *MAVIC, *BIRD, "--tasks", *tasks, "--n50", *(["1"] * len(tasks))])
    _assert_one_line_exit_2(proc, "1000 tasks requested; at most 32")
