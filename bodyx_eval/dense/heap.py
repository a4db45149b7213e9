"""Keep the memory a process frees for its next image-sized arrays (glibc `mallopt`).

Why: the dense pass makes a few dozen image-sized numpy temporaries per frame (grey
images, gradients, the whole-image match, per-patch copies: 0.1 to 2 MB each). glibc
serves each one above its mmap threshold with a fresh mapping, or trims the heap top once
the array is freed, so every frame's temporaries arrive as new pages and page-fault on
first touch. Where a page fault is expensive (sandboxed or virtualised kernels, such as
the machines the benchmarks here run on) that is a large part of the dense pass's time
outside the stereo match: the unit edge orientations of one 320 x 240 image took 10.2 ms
with glibc's defaults and 1.7 ms with the thresholds raised (the same code, one process
each, on a 2-core machine under load). With the thresholds raised, freed arrays stay in
the heap and the next frame's temporaries reuse them.

The setting is process-wide and only ever raises what the process keeps: memory freed
stays mapped for reuse instead of returning to the system, so the peak resident memory
(what the benchmark bounds) does not grow, while the resident memory between passes may
stay near that peak. Elsewhere than glibc (musl, macOS) it does nothing.
"""
from __future__ import annotations

import ctypes
import sys

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20    # glibc's own ceiling for its dynamic threshold on 64-bit systems
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD   # the ratio glibc keeps when it adjusts them itself

_kept = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds, once per process. True when they are set
    (now or before), False where there is no glibc `mallopt`."""
    global _kept
    if _kept:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _kept = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    return _kept
