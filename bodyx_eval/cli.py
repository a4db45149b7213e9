"""`bodyx-eval`: one sub-command per module in `bodyx_eval.commands`.

Each command module exposes `register(subparsers)` (adds its parser and sets
`func=run`) and `run(args) -> int`. Input errors raise `BodyxError` and become one
line on stderr with exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from bodyx_eval.errors import BodyxError

COMMANDS = ("verify", "ablate", "dense", "view")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bodyx-eval", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"bodyx_eval.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    prog = "bodyx-eval"
    try:
        args = build_parser().parse_args(argv)   # the help lists the plugins: a broken one is an error here
        prog = f"bodyx-eval {args.command}"
        return int(args.func(args) or 0)
    except BodyxError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bodyx-eval: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:   # disk full, an I/O error: the machine's, not the input's (finished caches stay)
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{prog}: error: {detail}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
