"""`bodyx-generate`: write a stereo dataset of the paper's robot test-bed.

Bad input (unknown preset/key/renderer, absurd sizes, an output directory that holds
something else, an unwritable path) is one line on stderr and exit code 2; nothing
already on disk is touched.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from generate.config import PRESETS, RENDERERS, ConfigError, build_config, load_toml


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bodyx-generate", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", help=f"one of: {', '.join(PRESETS)} (default: paper)")
    ap.add_argument("--out", required=True, type=Path, help="dataset directory to write")
    ap.add_argument("--seed", type=int, help="master seed (default 0)")
    ap.add_argument("--episodes", type=int, help="number of episodes (world changes between them)")
    ap.add_argument("--frames-per-episode", type=int, help="stereo frames per episode")
    ap.add_argument("--width", type=int, help="image width (px)")
    ap.add_argument("--height", type=int, help="image height (px)")
    ap.add_argument("--renderer", help=f"one of: {', '.join(RENDERERS)}")
    ap.add_argument("--format", help="comma-separated shard formats: parquet, mcap or an installed plugin's (default parquet)")
    ap.add_argument("--workers", type=int, default=1, help="parallel episode workers (default 1)")
    ap.add_argument("--resume", action="store_true", help="keep finished episodes whose checksums match, redo the rest")
    ap.add_argument("--config", type=Path, help="TOML file of config keys (applied after the preset)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key, e.g. --set world.n_objects=40 (repeatable)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def config_from_args(args: argparse.Namespace):
    overrides: dict[str, object] = {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set '{item}': expected KEY=VALUE")
        key, value = item.split("=", 1)
        overrides[key.strip()] = value.strip()
    flags = {"seed": args.seed, "episodes": args.episodes, "frames_per_episode": args.frames_per_episode,
             "camera.width": args.width, "camera.height": args.height, "renderer": args.renderer,
             "formats": None if args.format is None else [f.strip() for f in args.format.split(",")]}
    overrides.update({k: v for k, v in flags.items() if v is not None})
    file_values = load_toml(args.config) if args.config else None
    return build_config(args.preset, file_values, overrides)


def summary(manifest: dict, out: Path) -> str:
    t = manifest["totals"]
    cam = manifest["cameras"]
    return "\n".join([
        f"dataset     {out}",
        f"frames      {t['frames']} in {t['episodes']} episodes ({cam['width']}x{cam['height']}, "
        f"renderer {manifest['pybullet']['renderer']})",
        f"size        {t['bytes'] / 1e6:.1f} MB",
        f"body at centre  {100 * t['body_at_centre_share']:.1f} % of frames (centre 8x8 region mostly robot)",
        f"time        {t['seconds']:.1f} s",
    ])


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.workers < 1 or args.workers > 256:
            raise ConfigError(f"--workers: expected an integer in 1..256, got {args.workers}")
        cfg = config_from_args(args)
        from generate.run import generate  # heavy imports after argument checks

        manifest = generate(cfg, args.out, workers=args.workers, resume=args.resume, progress=not args.quiet)
    except ConfigError as exc:
        print(f"bodyx-generate: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bodyx-generate: interrupted; run again with --resume to finish", file=sys.stderr)
        return 130
    except OSError as exc:   # disk full, a file too large, an I/O error: the machine's, not the input's
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"bodyx-generate: error: writing {args.out} failed ({detail}); finished episodes are kept: "
              f"fix the cause and run again with --resume", file=sys.stderr)
        return 1
    print(summary(manifest, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
