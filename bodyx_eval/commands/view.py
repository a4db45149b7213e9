"""`bodyx-eval view DIR [--out recording.rrd] [--results reports/NAME]`: a rerun recording.

`--stride K` keeps every K-th frame and `--max-frames N` at most N of them: a recording's
size grows with its frames, and a viewer loads all of it before it shows the last one.
`--tab` picks the tab the viewer opens on; a tab whose data is absent is refused.

Where the recording goes follows rerun's script conventions (`rr.script_add_args`):
`--out FILE.rrd` or `--save FILE.rrd` writes a file; `--connect [--url URL]` sends it to a
running viewer, `--serve` serves it to a web viewer (until Ctrl-C), `--stdout` pipes it,
and `--spawn` (also the default when no destination is given) opens a new native viewer.
Exactly one destination: a combination is refused in one line, before anything is read.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from bodyx.cli import int_in, int_list_arg, path_arg
from bodyx_eval.errors import BodyxError

LIVE = ("connect", "serve", "stdout", "spawn")
TAB_CHOICES = ("dataset", "evaluation", "dense")   # bodyx_eval.view.recording.TABS

VOXEL_MIN_M, VOXEL_MAX_M = 1e-3, 10.0
"""--voxel's range (0 aside). open3d raises "voxel_size is too small" below the cloud's
extent / 2**31 (9.3e-9 m for the tiny preset's 20 m far plane). A voxel under 1 mm merges
no points: depth is stored in whole millimetres, and the cloud keeps every 2nd pixel,
1.6 mm apart already at the tiny preset's 5 cm near plane (Z * 2 / fx, fx = 62 px). Over
10 m one voxel holds most of a scene."""


def voxel_arg(text: str) -> float:
    """--voxel: 0 (no downsampling) or a size in metres in VOXEL_MIN_M..VOXEL_MAX_M."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if value == 0 or (math.isfinite(value) and VOXEL_MIN_M <= value <= VOXEL_MAX_M):
        return value
    raise argparse.ArgumentTypeError(f"expected a voxel size in metres in {VOXEL_MIN_M:g}..{VOXEL_MAX_M:g} "
                                     f"or 0 (no downsampling), got {text!r}")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="write or show a rerun recording of a dataset and, optionally, of its evaluation",
        description="Record a dataset (cameras, images, masks, depth point cloud, posture on the "
        "cell grid, joints) and, with --results, an evaluation report (variance maps, correction "
        "mosaic, predicted vs true body cells, mixture scatters) for rerun. Write it with --out "
        "FILE.rrd and open it with `rerun FILE`, or show it live with rerun's --connect, --serve "
        "or --spawn.",
    )
    parser.add_argument("dataset", type=path_arg, metavar="DIR", help="dataset directory (with manifest.json)")
    parser.add_argument("--out", type=path_arg, metavar="FILE.rrd", help="recording to write (the same as --save)")
    parser.add_argument("--results", type=path_arg, metavar="REPORT_DIR",
                        help="report directory written by `bodyx-eval ablate`")
    parser.add_argument("--max-frames", type=int_in(1, 10**9, "a number of frames"), metavar="N",
                        help="record at most N frames (the first N, or with --stride the first N kept)")
    parser.add_argument("--stride", type=int_in(1, 10**9, "a number of frames"), default=1, metavar="K",
                        help="record every K-th frame of the selection, starting with its first (default 1: all)")
    parser.add_argument("--tab", choices=TAB_CHOICES, default="dataset",
                        help="the tab the viewer opens on (default dataset); evaluation needs --results with an "
                             "ablation report, dense one with a dense report")
    parser.add_argument("--episodes", type=int_list_arg, metavar="LIST",
                        help="comma-separated episode indices, e.g. 0,2,5")
    parser.add_argument("--voxel", type=voxel_arg, default=0.05, metavar="M",
                        help=f"point-cloud voxel size in metres, {VOXEL_MIN_M:g}..{VOXEL_MAX_M:g}, "
                             f"or 0 for none (default 0.05)")
    rerun_script_args(parser)
    parser.add_argument("--spawn", action="store_true",
                        help="open a new native viewer (the default without another destination)")
    parser.set_defaults(func=run)


def rerun_script_args(parser: argparse.ArgumentParser) -> None:
    """rerun's script options, as `rr.script_add_args` adds them (rerun 0.41), without
    importing rerun (a second of start-up before `--help` could answer); `rr.script_setup`
    reads them in `run`. tests/test_startup.py keeps them equal to rerun's own. `--save`
    gets the same check as `--out` (rerun's is a plain string)."""
    parser.add_argument("--headless", action="store_true", help="Don't show GUI")
    parser.add_argument("--connect", dest="connect", action="store_true", help="Connect to an external viewer")
    parser.add_argument("--serve", dest="serve", action="store_true",
                        help="Host a GRPC & web server and open a web viewer connecting to it.")
    parser.add_argument("--url", type=str, default=None, help="Connect to this Rerun URL")
    parser.add_argument("--save", type=path_arg, default=None, help="Save data to a .rrd file at this path")
    parser.add_argument("--stdout", dest="stdout", action="store_true",
                        help="Log data to standard output, to be piped into a Rerun Viewer")


def run(args: argparse.Namespace) -> int:
    from bodyx_eval.view import recording  # open3d and the evaluation code load only for this command

    out = _file_destination(args)
    episodes = args.episodes
    if out is not None:
        counts = recording.build_recording(args.dataset, out, results=args.results, max_frames=args.max_frames,
                                           episodes=episodes, voxel_m=args.voxel, stride=args.stride,
                                           tab=args.tab)  # fmt: skip
        print(f"wrote {out}: {_counted(counts)}; open it with: {rerun_executable()} {out}", file=sys.stderr)
        return 0
    source = recording.open_source(args.dataset, results=args.results, max_frames=args.max_frames, episodes=episodes,
                                   stride=args.stride, tab=args.tab)
    counts = recording.stream_recording(args, source, voxel_m=args.voxel)
    print(f"sent {_counted(counts)}", file=sys.stderr)
    return 0


def _file_destination(args: argparse.Namespace) -> Path | None:
    """The file to write, or None to stream; refuses an impossible or ambiguous choice."""
    chosen = [f"--{name}" for name in ("out", "save") if getattr(args, name) is not None]
    chosen += [f"--{name}" for name in LIVE if getattr(args, name)]
    if len(chosen) > 1:
        raise BodyxError(f"{' and '.join(chosen)}: choose one destination for the recording")
    if args.url is not None and not args.connect:
        raise BodyxError(f"--url {args.url}: a viewer to connect to needs --connect")
    if args.headless and chosen in ([], ["--spawn"]):
        raise BodyxError("--headless: no viewer would show the recording and no file would keep it; "
                         "add --out FILE.rrd, --connect or --serve")
    return args.out if args.out is not None else args.save


def rerun_executable() -> str:
    """The rerun viewer installed beside this Python (a venv's `.venv/bin/rerun`, which
    `make demo` installs and no PATH need hold), else `rerun` from PATH."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else "rerun"


def _counted(counts: dict[str, int]) -> str:
    return f"{counts['frames']} frames, {counts['evaluation_entities']} evaluation entities"
