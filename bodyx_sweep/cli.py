"""`bodyx-sweep SPEC.toml --out reports/sweeps/NAME`: generate, build and score every point
of a sweep on Dask, then write sweep.csv, points.csv, summary.md and figures.

By default the tasks run on a `distributed.LocalCluster` with one worker per core; with
`--scheduler tcp://HOST:PORT` on an existing cluster (`dask scheduler`, `dask worker`),
whose workers must see the dataset store at the same path. Datasets live in a
content-addressed store (`--datasets`, shared by every sweep), so a rerun of a killed
sweep, or another sweep that shares a point, renders nothing twice. Bad input is one line
on stderr and exit 2, before any task runs or any directory is made; a scheduler that
cannot be reached, or a failing disk, is one line and exit 1 (`bodyx.cli.run_cli`).
"""
from __future__ import annotations

import argparse
import os
import socket
import sys
from pathlib import Path

from bodyx.cli import OneLineParser, int_in, path_arg, run_cli
from bodyx.schema.config import RENDERERS
from bodyx_eval.errors import BodyxError
from bodyx_sweep.interrupt import exit_interrupted

# Dask, pandas, matplotlib, PyBullet and the evaluator are imported in `run`, where they are
# used: `--help` and a bad argument answer without them.

DEFAULT_STORE = Path("datasets/store")
MAX_WORKERS = 1024
CONNECT_SECONDS = 5.0
"""How long the scheduler has to accept a connection before the sweep gives up (Dask's
own default is 30 s, then a traceback)."""
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")


def scheduler_arg(text: str) -> str:
    """`--scheduler`: a Dask address `SCHEME://HOST:PORT` (tcp, tls, ws, wss; no scheme
    means tcp), checked as it is parsed."""
    scheme, sep, rest = text.rpartition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, colon, port = rest.rpartition(":")
    if scheme not in SCHEDULER_SCHEMES or not colon or not host.strip("[]") or not port.isdigit() \
            or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a Dask scheduler address such as tcp://10.0.0.5:8786 "
                                         f"(schemes {', '.join(SCHEDULER_SCHEMES)}), got {text!r}")
    return text


def reach_scheduler(address: str, timeout: float = CONNECT_SECONDS) -> None:
    """Open and close one TCP connection to the scheduler, so that one that is not there
    is an `OSError` line (exit 1: the cluster is the machine's, not the input's) within
    `timeout` seconds, before anything is written."""
    rest = address.rpartition("://")[2]
    host, _, port = rest.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise OSError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s "
                      f"({exc.strerror or exc or type(exc).__name__})") from None


def check_directory(flag: str, path: Path, writable: bool = True) -> None:
    """`path` is a directory, or can be made one: it is not a file, and its nearest
    existing ancestor is a directory (this process may write in, when `writable`);
    otherwise the refusal would come after the work, when the first result is written.
    The store is not asked to be writable: a shared read-only store whose tables are all
    cached serves `--only-existing`."""
    if path.exists():
        if not path.is_dir():
            raise BodyxError(f"{flag} '{path}' exists and is not a directory")
        return
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise BodyxError(f"{flag} '{path}': '{ancestor}' is not a directory")
    if writable and not os.access(ancestor, os.W_OK | os.X_OK):
        raise BodyxError(f"{flag} '{path}': no permission to create it in '{ancestor}'")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="bodyx-sweep", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[2:]))
    p.add_argument("spec", type=path_arg, help="sweep spec (TOML), e.g. sweeps/gaze-jitter.toml")
    p.add_argument("--out", required=True, type=path_arg, help="report directory, e.g. reports/sweeps/gaze-jitter")
    p.add_argument("--datasets", type=path_arg, default=DEFAULT_STORE,
                   help=f"the content-addressed dataset store (default {DEFAULT_STORE}); on a cluster, "
                        "a path every worker sees")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_arg,
                       help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    where.add_argument("--serial", action="store_true", help="run every task in this process, one by one (no Dask)")
    p.add_argument("--workers", type=int_in(1, MAX_WORKERS, "a worker count"), default=None,
                   help="LocalCluster workers (default: one per core)")
    p.add_argument("--adopt", nargs="+", type=path_arg, default=[], metavar="DIR",
                   help="finished datasets made with bodyx-generate to link into the store first")
    p.add_argument("--only-existing", action="store_true",
                   help="render nothing: score only the datasets already in the store (a partial report)")
    p.add_argument("--renderer", choices=RENDERERS, default="auto",
                   help="renderer the datasets are drawn with (default: EGL where it loads); part of a dataset's address")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: write summary.md, points.csv and figures again from --out's sweep.csv")
    p.add_argument("--plan-only", action="store_true",
                   help="check the spec and print the plan and its render estimate, then stop: nothing is "
                        "rendered, scored or written (but --adopt's links)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    """The sweep; everything that can refuse (the spec and its whole plan, --out, the
    scheduler) is checked before the first directory is made."""
    from bodyx.progress import stage
    from bodyx_sweep.report import read_rows, write_report
    from bodyx_sweep.runner import cluster_client, plan_sweep, render_estimate, run_dask, run_serial
    from bodyx_sweep.spec import load_spec
    from bodyx_sweep.store import adopt, manifest_config
    from generate.run import resolve_renderer

    spec = load_spec(args.spec)
    check_directory("--out", args.out)
    check_directory("--datasets", args.datasets, writable=False)
    if args.report_only:
        written = write_report(spec, read_rows(args.out / "sweep.csv"), args.out)
        print(f"bodyx-sweep: wrote {len(written)} files from {args.out / 'sweep.csv'}", file=sys.stderr)
        return 0
    if args.scheduler is not None:
        reach_scheduler(args.scheduler)
    for dataset in args.adopt:   # every one read first: a bad one refused before any is linked
        manifest_config(dataset)
    for dataset in args.adopt:
        print(f"bodyx-sweep: adopted {dataset} as {adopt(dataset, args.datasets)}", file=sys.stderr)
    renderer = resolve_renderer(args.renderer)
    plan = plan_sweep(spec, args.datasets, renderer, only_existing=args.only_existing)
    n_points = sum(1 for _ in spec.points())
    print(f"bodyx-sweep: {n_points} point(s) x {len(spec.seeds)} seed(s): {len(plan.datasets)} dataset(s) "
          f"({plan.frames_to_render()} frames to render), {len(plan.tables)} cell table(s), "
          f"{len(plan.scores)} score task(s); store {args.datasets}"
          + (f"; {len(plan.skipped)} dataset(s) not rendered yet, skipped" if plan.skipped else ""), file=sys.stderr)
    print(render_estimate(plan), file=sys.stderr, flush=True)
    if args.plan_only:
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    if args.serial:
        rows = run_serial(plan, args.out, progress=not args.quiet)
    else:
        with cluster_client(args.scheduler, args.workers) as client:
            rows = run_dask(plan, args.out, client, progress=not args.quiet,
                            on_start=lambda link: print(f"bodyx-sweep: Dask dashboard {link}", file=sys.stderr))
    with stage("bodyx-sweep: writing sweep.csv, points.csv, summary.md and figures", enabled=not args.quiet):
        written = write_report(spec, rows, args.out, missing=len(plan.skipped))
    print(f"bodyx-sweep: wrote {len(written)} files: {args.out / 'summary.md'}, {args.out / 'sweep.csv'}",
          file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Exit 0 done, 1 the machine failed (a disk, an unreachable scheduler), 2 bad input,
    130 Ctrl-C: each one line on stderr (`bodyx.cli.run_cli`)."""
    code = run_cli("bodyx-sweep", lambda: run(build_parser().parse_args(argv)),
                   interrupted="interrupted; run the same command again to finish (finished tasks are kept)")
    if code == 130 and argv is None:   # the program's own Ctrl-C, not a caller's: exit now (interrupt.exit_interrupted)
        exit_interrupted(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
