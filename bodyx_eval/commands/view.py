"""`bodyx-eval view DIR --out recording.rrd [--results reports/NAME]`: a rerun recording."""
from __future__ import annotations

import argparse
import sys

from bodyx_eval.errors import BodyxError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="write a rerun recording (.rrd) of a dataset and, optionally, of its evaluation",
        description="Write a rerun recording of a dataset (cameras, images, masks, depth point cloud, "
        "joints) and, with --results, of an evaluation report (variance maps, correction mosaic, "
        "predicted vs true body cells, mixture scatters). Open it with `rerun FILE`.",
    )
    parser.add_argument("dataset", metavar="DIR", help="dataset directory (with manifest.json)")
    parser.add_argument("--out", required=True, metavar="FILE.rrd", help="recording to write")
    parser.add_argument("--results", metavar="REPORT_DIR", help="report directory written by `bodyx-eval ablate`")
    parser.add_argument("--max-frames", type=int, metavar="N", help="record only the first N frames")
    parser.add_argument("--episodes", metavar="LIST", help="comma-separated episode indices, e.g. 0,2,5")
    parser.add_argument("--voxel", type=float, default=0.05, metavar="M", help="point-cloud voxel size in metres (default 0.05)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bodyx_eval.view import build_recording  # rerun and open3d load only for this command

    counts = build_recording(
        args.dataset,
        args.out,
        results=args.results,
        max_frames=args.max_frames,
        episodes=_episodes(args.episodes),
        voxel_m=args.voxel,
    )
    print(
        f"wrote {args.out}: {counts['frames']} frames, {counts['evaluation_entities']} evaluation entities; "
        f"open it with: rerun {args.out}",
        file=sys.stderr,
    )
    return 0


def _episodes(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        episodes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise BodyxError(f"--episodes {text!r}: expected comma-separated integers, e.g. 0,2,5") from None
    if not episodes:
        raise BodyxError(f"--episodes {text!r}: expected at least one episode index")
    return episodes
