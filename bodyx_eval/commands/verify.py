"""`bodyx-eval verify DIR`: check a dataset against its contract and list every problem."""

from __future__ import annotations

import argparse
from pathlib import Path

from bodyx.cli import path_arg
from bodyx_eval.errors import BodyxError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check a dataset: manifest, schema, shard checksums, row counts, Parquet columns",
        description="Check a dataset directory against docs/DATASET.md. Exit 0 when sound, "
        "1 with one line per problem otherwise, 2 when DIR is not a directory.",
    )
    parser.add_argument("dir", type=path_arg, metavar="DIR", help="dataset directory (holds manifest.json)")
    parser.add_argument("--deep", action="store_true",
                        help="also decode every image of every row (reads the whole dataset)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bodyx_eval.dataset import read_manifest   # the readers load here, not with the parser
    from bodyx_eval.verify import CHECKED, DEEP_CHECKED, verify_dataset

    root: Path = args.dir
    if not root.is_dir():
        raise BodyxError(f"{root}: not a directory (expected a bodyx dataset directory)")
    problems = verify_dataset(root, progress=not args.no_progress, deep=args.deep)
    if problems:
        for line in problems:
            print(line)
        print(f"{root}: {len(problems)} problem(s)")
        return 1
    totals = read_manifest(root).get("totals", {})
    print(f"{root}: OK ({totals.get('episodes')} episodes, {totals.get('frames')} frames)")
    print(f"checked: {CHECKED}" + (f", {DEEP_CHECKED}" if args.deep else " (--deep: every image of every row)"))
    return 0
