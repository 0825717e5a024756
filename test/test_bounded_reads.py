"""Issue 22 item 4 (fault E): every file a user names is read bounded, and a device, a FIFO or a directory is
one line and exit code 2, never a hang, a 23.8 GB process or a traceback.

Each entry point is the installed executable, given /dev/zero, /dev/urandom, a FIFO with no writer and a
directory (behind a symlink with the file's usual suffix, so the suffix checks pass and the read is what is
tested). Each case has its own deadline: a hang or an unbounded read ends in a timeout, a failure here.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from rpa_common.testing import resolve

KINDS = {  # what the path is -> the words of the one line
    "zero": ("/dev/zero", "character device"),
    "urandom": ("/dev/urandom", "character device"),
    "fifo": (None, "FIFO"),
    "directory": (None, "directory"),
}


@pytest.fixture
def paths(tmp_path):
    """{kind: a path ending in .yaml that is that kind} (a symlink for the devices)."""
    out = {}
    for kind, (target, _) in KINDS.items():
        p = tmp_path / f"{kind}.yaml"
        if kind == "fifo":
            os.mkfifo(p)
        elif kind == "directory":
            p.mkdir()
        else:
            p.symlink_to(target)
        out[kind] = p
    return out


def run_all(cmds: dict[str, list[str]], timeout_s: float = 60.0) -> dict[str, subprocess.CompletedProcess]:
    """Start every command at once (the nodes take seconds each), then collect them."""
    procs = {k: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k, c in cmds.items()}
    out = {}
    for k, p in procs.items():
        try:
            o, e = p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            o, e = p.communicate()
            pytest.fail(f"{k}: still running after {timeout_s:g} s (an unbounded read, or blocked): {e[-500:]}")
        out[k] = subprocess.CompletedProcess(cmds[k], p.returncode, o, e)
    return out


def check(results: dict[str, subprocess.CompletedProcess], what: str) -> None:
    for kind, r in results.items():
        lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip() and "[WARN]" not in ln]
        assert r.returncode == 2, (kind, r.returncode, r.stderr[-2000:])
        assert len(lines) == 1 and "Traceback" not in r.stderr, (kind, r.stderr[-2000:])
        assert what in lines[0] and KINDS[kind][1] in lines[0], (kind, lines[0])


CLI = {
    "sensor_quality --camera-info": (["rpa_sensor_quality", "sensor_quality"], ["envelope", "--camera-info"],
                                     "camera_info file"),
    "sensor_quality --db": (["rpa_sensor_quality", "sensor_quality"], ["envelope", "--camera", "x", "--db"],
                            "camera database"),
    "sensor_quality --criteria": (["rpa_sensor_quality", "sensor_quality"],
                                  ["envelope", "--camera", "dji_mavic_2_pro", "--target", "least_sandpiper",
                                   "--criteria"], "criteria file"),
    "bringup": (["rpa_vision_bringup", "bringup"], ["--check"], "bring-up file"),
}


@pytest.mark.parametrize("entry", list(CLI))
def test_a_cli_given_a_device_fifo_or_directory_says_so_in_one_line(paths, entry):
    (pkg, exe), args, what = CLI[entry]
    check(run_all({k: [resolve(pkg, exe), *args, str(p)] for k, p in paths.items()}), what)


NODES = {
    "camera_node camera_info_url": ("rpa_camera", "camera_node", "camera_info_url", "camera_info file"),
    "sensor_quality_node camera_db_file": ("rpa_sensor_quality", "sensor_quality_node", "camera_db_file",
                                           "camera database"),
    "bridge_node signing_key_file": ("rpa_mavlink_bridge", "bridge_node", "signing_key_file", "signing key file"),
}


@pytest.mark.ros
@pytest.mark.parametrize("entry", list(NODES))
def test_a_node_given_a_device_fifo_or_directory_exits_2_in_one_line(paths, entry):
    pkg, exe, param, what = NODES[entry]
    extra = ["-p", "source:=sim"] if exe == "camera_node" else []
    check(run_all({k: [resolve(pkg, exe), "--ros-args", *extra, "-p", f"{param}:={p}"]
                   for k, p in paths.items()}), what)


@pytest.mark.ros
def test_a_params_file_that_is_a_device_fifo_or_directory_stops_the_node_before_rcl_reads_it(paths):
    exe = resolve("rpa_mavlink_bridge", "bridge_node")
    check(run_all({k: [exe, "--ros-args", "--params-file", str(p)] for k, p in paths.items()}), "params file")


def test_the_library_reader_refuses_a_big_file_and_reads_at_most_the_limit(tmp_path):
    from rpa_common.errors import UserError, read_user_bytes

    big = tmp_path / "big.yaml"
    big.write_bytes(b"a" * (1 << 20 | 1))
    with pytest.raises(UserError, match=r"is 1048577 bytes, over the 1 MiB limit") as e:
        read_user_bytes(big, "camera_info file")
    assert "\n" not in str(e.value)
    assert read_user_bytes(big, "x", max_bytes=2 << 20) == b"a" * (1 << 20 | 1)
    # a process reading /dev/zero through it stays small (the CLI grew to 23.8 GB)
    # a process reading /dev/zero through it does not grow (the CLI grew to 23.8 GB)
    code = ("import resource; from rpa_common.errors import read_user_bytes, UserError\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "try: read_user_bytes('/dev/zero', 'x')\nexcept UserError as e: print(e)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                         check=True).stdout.splitlines()
    assert "it is a character device" in out[0] and int(out[1]) < 10_000  # kB
