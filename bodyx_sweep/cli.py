"""`bodyx-sweep SPEC.toml --out reports/sweeps/NAME`: generate, build and score every point
of a sweep on Dask, then write sweep.csv, points.csv, summary.md and figures.

By default the tasks run on a `distributed.LocalCluster` with one worker per core; with
`--scheduler tcp://HOST:PORT` on an existing cluster (`dask scheduler`, `dask worker`),
whose workers must see the dataset store at the same path. Datasets live in a
content-addressed store (`--datasets`, shared by every sweep), so a rerun of a killed
sweep, or another sweep that shares a point, renders nothing twice. Bad input is one line
on stderr and exit 2, before any task runs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bodyx_eval.errors import BodyxError
from bodyx_sweep.report import read_rows, write_report
from bodyx_sweep.runner import cluster_client, plan_sweep, run_dask, run_serial
from bodyx_sweep.spec import load_spec
from bodyx_sweep.store import adopt
from generate.config import RENDERERS, ConfigError
from generate.run import resolve_renderer

DEFAULT_STORE = Path("datasets/store")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bodyx-sweep", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[2:]))
    p.add_argument("spec", type=Path, help="sweep spec (TOML), e.g. sweeps/gaze-jitter.toml")
    p.add_argument("--out", required=True, type=Path, help="report directory, e.g. reports/sweeps/gaze-jitter")
    p.add_argument("--datasets", type=Path, default=DEFAULT_STORE,
                   help=f"the content-addressed dataset store (default {DEFAULT_STORE}); on a cluster, "
                        "a path every worker sees")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    where.add_argument("--serial", action="store_true", help="run every task in this process, one by one (no Dask)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--adopt", nargs="+", type=Path, default=[], metavar="DIR",
                   help="finished datasets made with bodyx-generate to link into the store first")
    p.add_argument("--only-existing", action="store_true",
                   help="render nothing: score only the datasets already in the store (a partial report)")
    p.add_argument("--renderer", choices=RENDERERS, default="auto",
                   help="renderer the datasets are drawn with (default: EGL where it loads); part of a dataset's address")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: write summary.md, points.csv and figures again from --out's sweep.csv")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    if args.workers is not None and args.workers < 1:
        raise BodyxError(f"--workers must be >= 1, got {args.workers}")
    if args.out.exists() and not args.out.is_dir():
        raise BodyxError(f"--out '{args.out}' exists and is not a directory")
    if args.report_only:
        written = write_report(spec, read_rows(args.out / "sweep.csv"), args.out)
        print(f"bodyx-sweep: wrote {len(written)} files from {args.out / 'sweep.csv'}", file=sys.stderr)
        return 0
    for dataset in args.adopt:
        print(f"bodyx-sweep: adopted {dataset} as {adopt(dataset, args.datasets)}", file=sys.stderr)
    renderer = resolve_renderer(args.renderer)
    plan = plan_sweep(spec, args.datasets, renderer, only_existing=args.only_existing)
    n_points = sum(1 for _ in spec.points())
    print(f"bodyx-sweep: {n_points} point(s) x {len(spec.seeds)} seed(s): {len(plan.datasets)} dataset(s) "
          f"({plan.frames_to_render()} frames to render), {len(plan.tables)} cell table(s), "
          f"{len(plan.scores)} score task(s); store {args.datasets}"
          + (f"; {len(plan.skipped)} dataset(s) not rendered yet, skipped" if plan.skipped else ""), file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.serial:
        rows = run_serial(plan, args.out, progress=not args.quiet)
    else:
        with cluster_client(args.scheduler, args.workers) as client:
            rows = run_dask(plan, args.out, client, progress=not args.quiet,
                            on_start=lambda link: print(f"bodyx-sweep: Dask dashboard {link}", file=sys.stderr))
    written = write_report(spec, rows, args.out, missing=len(plan.skipped))
    print(f"bodyx-sweep: wrote {len(written)} files: {args.out / 'summary.md'}, {args.out / 'sweep.csv'}",
          file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (BodyxError, ConfigError) as exc:
        print(f"bodyx-sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bodyx-sweep: interrupted; run the same command again to finish (finished tasks are kept)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
