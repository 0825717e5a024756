"""Keep large freed buffers in the process (glibc malloc), so a node that receives images does not
pay for fresh pages on every frame.

A 1280x720 bgr8 Image is 2.7 MB. Receiving one, Fast DDS, rclpy and numpy each allocate a buffer of
that size and free it again. With glibc's defaults a block that large is either mapped afresh
(``mmap``) or, once several are freed together, handed back to the kernel (heap trimming): the next
frame then touches about 2,000 new pages (675 per 2.7 MB buffer). Those page faults, not the copies,
were the receive cost: a bare rclpy subscriber took 60,000 minor faults/s and 25 % of a core at
30 fps, 7 % with this (test/bench/bench_vps_cpu.py).

:func:`keep_large_buffers` raises the mmap threshold and the trim threshold, so those blocks come
from the heap and stay there for the next frame. The cost: the heap keeps its peak size (a few
frames) instead of shrinking. :func:`rpa_common.node_main.run_node` calls it for every node unless
the environment sets ``RPA_KEEP_LARGE_BUFFERS=0`` (glibc's defaults; the benchmark's "before").
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD = 32 << 20
"""Blocks below this (32 MiB, glibc's ceiling for it on 64-bit) come from the heap, not mmap."""
TRIM_THRESHOLD = 256 << 20
"""Free memory at the top of the heap is returned to the kernel only above this (256 MiB)."""


ENV = "RPA_KEEP_LARGE_BUFFERS"


def keep_large_buffers(mmap_threshold: int = MMAP_THRESHOLD, trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Set glibc malloc's mmap and trim thresholds for this process; False where there is no glibc
    ``mallopt`` (another C library) or it refused a value. Never raises."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, int(mmap_threshold))) & bool(mallopt(M_TRIM_THRESHOLD, int(trim_threshold)))


def keep_large_buffers_unless_disabled() -> bool:
    """:func:`keep_large_buffers`, unless ``RPA_KEEP_LARGE_BUFFERS=0``."""
    import os

    return os.environ.get(ENV, "1").strip() != "0" and keep_large_buffers()
