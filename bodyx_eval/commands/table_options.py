"""The command-line options shared by `ablate` and `dense`: the datasets and the report
directory, and what decides a table: the posture quantizer and the attributes'
parameters, each a JSON value on one argument.
Parsed in `run` rather than by argparse's `type=`, so a bad value is the CLI's one
error line (exit 2) like every other input error, not argparse's usage dump."""
from __future__ import annotations

import argparse
import json
from typing import Any

from bodyx.cli import int_in, path_arg
from bodyx_eval.errors import BodyxError
from bodyx_eval.commands.choices import DEFAULT_MIN_VISITS

# Counts checked as they are parsed (a negative or absurd count is refused before any
# dataset is opened); the upper bounds only keep a typo from reading as "all of it".
FRAMES = int_in(1, 10**9, "a number of frames")
WORKERS = int_in(1, 1024, "a number of worker processes")
VISITS = int_in(1, 10**6, "a number of visits")

POLICY_HELP = ("zero (a failure counts as 0 px), exclude (valid visits only; a cell with too few has no value), "
               "random (each failure a uniform stand-in over the attribute's failure range, disparity "
               "[0, num_disparities] px: the expected variance over such stand-ins, in closed form, no draws) "
               "or random@W (the same with each stand-in uniform on [low, low + W], W > 0 px, e.g. random@16)")
"""`--failure-policy`'s values, as `ablate` and `dense` describe them (bodyx_eval.variance)."""


def add_report_command(subparsers: argparse._SubParsersAction, name: str, summary: str, doc: str,
                       out_example: str) -> argparse.ArgumentParser:
    """A subcommand that reads dataset directories and writes one report directory."""
    p = subparsers.add_parser(name, help=summary, description=" ".join(doc.splitlines()[:2]))
    # nargs="*": none given is the command's own one-line error (or `ablate --report-only`)
    p.add_argument("datasets", nargs="*", type=path_arg, metavar="DIR", help="dataset directories (e.g. one per seed)")
    p.add_argument("--out", required=True, type=path_arg, help=f"report directory, e.g. {out_example}")
    return p


def register(p: argparse.ArgumentParser, quantizer_help: str) -> None:
    p.add_argument("--quantizer", default="grid", help=quantizer_help)
    p.add_argument("--min-visits", type=VISITS, default=DEFAULT_MIN_VISITS, metavar="N",
                   help=f"keep only posture cells with at least N visits (default {DEFAULT_MIN_VISITS}); with more "
                        "varying joints than the head's two (e.g. the `moving-arm` preset) a grid has far more "
                        "cells than frames: use a coarser quantizer (kmeans chooses its k from the frames) or a "
                        "lower N")
    p.add_argument("--attribute-params", default="{}", metavar="JSON",
                   help="attributes' parameters, a JSON object of attribute -> object of parameters, "
                        "e.g. '{\"disparity\": {\"matcher\": \"bm\", \"num_disparities\": 64}}' (default: none)")


def quantizer_spec(text: str) -> str | dict[str, Any]:
    """--quantizer: a registry name, or a JSON object when it starts with `{`."""
    return json_object("--quantizer", text) if text.lstrip().startswith("{") else text


def json_object(option: str, text: str) -> dict[str, Any]:
    """`text` parsed as a JSON object; anything else is one BodyxError line naming `option`.
    What the object may hold is checked by the settings it goes into."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BodyxError(f"{option}: not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise BodyxError(f"{option}: expected a JSON object, got {text.strip()[:60]}")
    return value
