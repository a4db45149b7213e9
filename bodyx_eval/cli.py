"""`bodyx-eval`: one sub-command per module in `bodyx_eval.commands`.

Each command module exposes `register(subparsers)` (adds its parser and sets
`func=run`) and `run(args) -> int`. How a run ends becomes an exit code and at most one
line on stderr through `bodyx.cli.run_cli`: bad input (`BodyxError`, or an argument that
argparse refuses) 2, a machine fault (`OSError`) 1, Ctrl-C 130; the line names the
sub-command once it is known.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from bodyx.cli import OneLineParser, run_cli

COMMANDS = ("verify", "ablate", "dense", "view")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="bodyx-eval", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"bodyx_eval.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    prog = ["bodyx-eval"]   # the sub-command joins it once parsed

    def body() -> int:
        args = build_parser().parse_args(argv)   # the help lists the plugins: a broken one is an error here
        prog[0] = f"bodyx-eval {args.command}"
        return int(args.func(args) or 0)

    # an OSError (disk full, an I/O error) is the machine's, not the input's: finished caches stay
    return run_cli(lambda: prog[0], body)


if __name__ == "__main__":
    sys.exit(main())
