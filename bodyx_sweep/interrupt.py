"""How `bodyx-sweep` ends after a Ctrl-C: a module of its own, with nothing heavy to import,
so that the CLI can reach it before (or without) the runner's imports."""
from __future__ import annotations

import os
import sys
from typing import NoReturn


def exit_interrupted(code: int = 130) -> NoReturn:
    """End the process at once after a Ctrl-C whose line is printed: flush the streams and
    skip the interpreter's teardown. By then nothing is left for it to do for the sweep
    (every result is on disk, written atomically; the cluster is closed and its workers
    killed; the generator stopped its render processes itself), and freeing the modules a
    sweep imports took 1.7 s on a loaded 2-core machine, most of a Ctrl-C's latency
    (benchmarks/sweep_interrupt.py). For a program's `main` only: it never returns."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed or broken stream: nothing more can be said
            pass
    os._exit(code)
