"""Progress on stderr that never goes silent: tqdm bars and stage lines.

A long run is watched in a terminal or read later from a log. In a terminal a bar
redraws in place; when stderr is not a terminal (a background run, `2> log`, a test's
pipe) tqdm would write every redraw after a carriage return onto one endless line, so
there each redraw becomes a line of its own and redraws are at most `LOG_INTERVAL`
seconds apart (a bar's last state, at its close, is always written). A phase without a
count of its own (drawing figures, writing tables) is a `stage`: one line when it
starts and one when it ends, with its wall time.
"""
from __future__ import annotations

import re
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

from tqdm import tqdm

LOG_INTERVAL = 30.0
"""Seconds between a bar's lines when stderr is not a terminal."""
TERMINAL_INTERVAL = 0.1   # tqdm's own default
_CURSOR = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class LineWriter:
    """A file for tqdm that turns every redraw into one line: carriage returns and cursor
    moves (a second bar's position) are dropped, blank redraws (a bar clearing itself)
    are skipped, and what is left ends with a newline."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def write(self, text: str) -> int:
        line = _CURSOR.sub("", text).replace("\r", "").strip()
        if line:
            self.stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def is_terminal(stream: TextIO | None = None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return stream.isatty()
    except (AttributeError, ValueError):   # a closed or file-less stream
        return False


def bar(total: int | None, desc: str, unit: str, *, disable: bool = False, position: int | None = None,
        **kwargs: Any) -> tqdm:
    """A tqdm bar on stderr (see the module docstring). `total` None: a count without a
    total (tqdm then shows the count and rate, never a percentage)."""
    terminal = is_terminal()
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, position=position if terminal else None,
                file=sys.stderr if terminal else LineWriter(sys.stderr),
                mininterval=TERMINAL_INTERVAL if terminal else LOG_INTERVAL,
                dynamic_ncols=terminal, **kwargs)


@contextmanager
def stage(what: str, enabled: bool = True) -> Iterator[None]:
    """Say on stderr that `what` begins, and when it has ended, how long it took."""
    if not enabled:
        yield
        return
    print(f"{what} ...", file=sys.stderr, flush=True)
    started = time.perf_counter()
    yield
    print(f"{what}: done in {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
