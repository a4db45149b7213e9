"""What the three commands (`bodyx-generate`, `bodyx-eval`, `bodyx-sweep`) share at
their boundary: one map from an exception to an exit code, and argument types that
check a value when it is parsed, before any work starts.

Exit codes:
- 0 done;
- 1 the machine's fault (an `OSError`: disk full, a file too large, an I/O error);
- 2 bad input (`bodyx.errors.InputError`, or argparse's own usage errors);
- 130 interrupted (Ctrl-C).

Each is one line on stderr, never a traceback. A traceback is left only for a bug.
Standard library only: `--help` and a bad argument must answer before anything heavy
is imported.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from bodyx.errors import InputError

SEED_MAX = 2**32 - 1   # numpy's SeedSequence and scikit-learn's random_state take 0..2**32-1


def run_cli(prog: str | Callable[[], str], body: Callable[[], int | None], *,
            interrupted: str = "interrupted",
            machine_error: Callable[[str], str] = lambda detail: detail) -> int:
    """Run `body` and turn how it ends into an exit code and at most one line on stderr.

    `prog` names the command in the line (a callable: a sub-command known only after
    parsing); `interrupted` is the Ctrl-C line; `machine_error(detail)` words an
    `OSError`'s first line (the generator says that finished episodes are kept).
    """
    safe_streams()
    try:
        return int(body() or 0)
    except InputError as exc:
        _say(exc.prog if isinstance(exc, UsageError) else prog, f"error: {exc}")
        return 2
    except KeyboardInterrupt:
        _say(prog, interrupted)
        return 130
    except OSError as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        _say(prog, f"error: {machine_error(detail)}")
        return 1


class UsageError(InputError):
    """An argument argparse refused, with the (sub-)parser that refused it, so the one
    error line names the sub-command even though parsing never finished."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser, but a refused argument raises `UsageError` instead of printing
    the usage block and exiting: bad input is one line through `run_cli`, like every other
    (`--help` still shows the usage). Sub-parsers are made with the parent's class, so
    every sub-command behaves the same."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(self.prog, message)


def safe_streams() -> None:
    """Print any path, even one whose bytes are not UTF-8 (Python holds those as
    surrogate escapes, which a strict UTF-8 stream refuses to encode): such bytes are
    shown as backslash escapes instead of raising in the middle of an error message."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="backslashreplace")
            except (ValueError, OSError):   # a closed or detached stream: nothing to protect
                pass


def _say(prog: str | Callable[[], str], message: str) -> None:
    name = prog() if callable(prog) else prog
    print(f"{name}: {message}", file=sys.stderr)


# ------------------------------------------------------------------ argument types
def path_arg(text: str) -> Path:
    """A path argument: not empty, and valid UTF-8, since reports and manifests record
    paths as UTF-8 text (a name with other bytes could be opened but not written down)."""
    if text == "":
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    try:
        os.fsencode(text).decode("utf-8")
    except UnicodeDecodeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not valid UTF-8; bodyx records paths as UTF-8 text, "
                                         "rename it") from None
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} contains a NUL byte; no file can have that name")
    return Path(text)


def int_in(lo: int, hi: int, what: str = "an integer") -> Callable[[str], int]:
    """An integer argument in lo..hi, checked as it is parsed."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {lo}..{hi}, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected {what} in {lo}..{hi}, got {value}")
        return value
    parse.__name__ = "integer"
    return parse


seed_arg = int_in(0, SEED_MAX, "a seed")
seed_arg.__name__ = "seed"


def float_in(lo: float, hi: float, what: str = "a number") -> Callable[[str], float]:
    """A finite number argument in [lo, hi], checked as it is parsed."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {lo:g}..{hi:g}, got {text!r}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"expected {what} in {lo:g}..{hi:g}, got {text}")
        return value
    parse.__name__ = "number"
    return parse


def int_list_arg(text: str) -> list[int]:
    """Comma-separated non-negative integers (`0,2,5`): every item present, none repeated."""
    parts = [p.strip() for p in text.split(",")]
    if any(p == "" for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: an empty item; expected comma-separated integers, e.g. 0,2,5")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers, e.g. 0,2,5") from None
    if any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: expected non-negative integers")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: an index given twice")
    return values
int_list_arg.__name__ = "list"
