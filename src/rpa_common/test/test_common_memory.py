"""keep_large_buffers: freeing and re-allocating frame-sized buffers no longer faults in fresh pages."""

from __future__ import annotations

import subprocess
import sys

import pytest

_CHILD = """
import resource, sys
from rpa_common.memory import keep_large_buffers_unless_disabled
print(keep_large_buffers_unless_disabled())
def faults_per_round():
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        frames = [bytearray(1280 * 720 * 3) for _ in range(3)]  # zeroed: every page is touched
        del frames
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 20
faults_per_round()
print(faults_per_round())
"""


def _faults(env_value: str) -> tuple[str, float]:
    import os

    env = {**os.environ, "RPA_KEEP_LARGE_BUFFERS": env_value}
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True,
                         timeout=60).stdout.split()
    return out[0], float(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_frame_sized_buffers_are_reused_instead_of_faulted_in() -> None:
    on, faults_on = _faults("1")
    off, faults_off = _faults("0")
    assert (on, off) == ("True", "False")
    pages = 3 * 1280 * 720 * 3 / 4096  # 2025 pages in three 720p bgr8 frames
    assert faults_off > 0.5 * pages, "glibc's defaults fault the buffers in afresh (the cost this removes)"
    assert faults_on < 0.02 * pages
