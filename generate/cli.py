"""`bodyx-generate`: write a stereo dataset of the paper's robot test-bed.

Config values are applied in one order, later winning: the preset < the `--config` file
< the flags (`--seed`, `--episodes`, ...) < `--set KEY=VALUE`. Bad input (unknown
preset/key/renderer, absurd sizes, an output directory that holds something else, an
unwritable path) is one line on stderr and exit code 2; nothing already on disk is
touched. Every flag is typed and range-checked as it is parsed, with the schema's own
bounds (`bodyx/schema/config.py`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bodyx.cli import OneLineParser, int_in, path_arg, run_cli, seed_arg
from generate.choices import PRESET_NAMES, RENDERERS
from generate.errors import ConfigError

if TYPE_CHECKING:
    from generate.config import GeneratorConfig

PROG = "bodyx-generate"
WORKERS_MAX = 256


def schema_bounds(key: str) -> tuple[int, int]:
    """The schema's (ge, le) bounds of the integer config key `key`."""
    from annotated_types import Ge, Le

    from generate.config import GeneratorConfig

    section, _, name = key.rpartition(".")
    model = GeneratorConfig.model_fields[section].annotation if section else GeneratorConfig
    meta = model.model_fields[name].metadata
    return next(m.ge for m in meta if isinstance(m, Ge)), next(m.le for m in meta if isinstance(m, Le))


def _bounded(key: str, what: str):
    """An int_in argument type with the schema's bounds for `key` (one source of a range),
    read when the flag is parsed: building the parser (and `--help`) loads no schema."""
    def parse(text: str) -> int:
        return int_in(*schema_bounds(key), what)(text)
    parse.__name__ = "integer"
    return parse


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                 epilog="Order (later wins): --preset < --config FILE < the flags above < --set KEY=VALUE.")
    ap.add_argument("--preset", default="paper", help=f"one of: {', '.join(PRESET_NAMES)} (default: paper)")
    ap.add_argument("--out", required=True, type=path_arg, help="dataset directory to write")
    ap.add_argument("--seed", type=seed_arg, help="master seed, 0..2**32-1 (default 0)")
    ap.add_argument("--episodes", type=_bounded("episodes", "an episode count"),
                    help="number of episodes (world changes between them)")
    ap.add_argument("--frames-per-episode", type=_bounded("frames_per_episode", "a frame count"),
                    help="stereo frames per episode")
    ap.add_argument("--width", type=_bounded("camera.width", "a width (px)"), help="image width (px)")
    ap.add_argument("--height", type=_bounded("camera.height", "a height (px)"), help="image height (px)")
    ap.add_argument("--renderer", help=f"one of: {', '.join(RENDERERS)}")
    ap.add_argument("--format", help="comma-separated shard formats: parquet, mcap or an installed plugin's (default parquet)")
    ap.add_argument("--image-codec", help="Parquet image cells: png (default; Foxglove and rerun read it) or raw-zstd "
                    "(cheaper to write and read; docs/DATASET.md, Image codecs)")
    ap.add_argument("--workers", type=int_in(1, WORKERS_MAX, "a worker count"), default=1,
                    help=f"parallel episode workers, 1..{WORKERS_MAX} (default 1)")
    ap.add_argument("--resume", action="store_true", help="keep finished episodes whose checksums match, redo the rest")
    ap.add_argument("--config", type=path_arg, help="TOML file of config keys (after the preset, before the flags)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="set a config key, e.g. --set world.n_objects=40 (repeatable; applied last, "
                         "after --config and the flags; VALUE is read as a TOML value)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def config_from_args(args: argparse.Namespace) -> GeneratorConfig:
    """The config the arguments ask for: preset < --config file < flags < --set."""
    from generate.config import build_config, load_toml   # pydantic and the schema load here, after parsing

    set_values: dict[str, str] = {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set '{item}': expected KEY=VALUE")
        key, value = item.split("=", 1)
        set_values[key.strip()] = value.strip()
    flags = {"seed": args.seed, "episodes": args.episodes, "frames_per_episode": args.frames_per_episode,
             "camera.width": args.width, "camera.height": args.height, "renderer": args.renderer,
             "formats": None if args.format is None else [f.strip() for f in args.format.split(",")],
             "image_codec": args.image_codec}
    file_values = load_toml(args.config) if args.config else None
    return build_config(args.preset, file_values, {k: v for k, v in flags.items() if v is not None}, set_values)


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
    """Parse, build the config, generate; every way it can end is an exit code and at
    most one line on stderr (`bodyx.cli.run_cli`)."""
    out: list[Path] = []   # known once parsed: the machine-error line names it

    def body() -> int:
        args = build_parser().parse_args(argv)
        out.append(args.out)
        cfg = config_from_args(args)
        from generate.run import generate  # heavy imports after argument checks

        manifest = generate(cfg, args.out, workers=args.workers, resume=args.resume, progress=not args.quiet)
        print(summary(manifest, args.out))
        return 0

    def machine_error(detail: str) -> str:
        where = out[0] if out else "the dataset"
        return (f"writing {where} failed ({detail}); finished episodes are kept: "
                f"fix the cause and run again with --resume")

    return run_cli(PROG, body, interrupted="interrupted; run again with --resume to finish",
                   machine_error=machine_error)


if __name__ == "__main__":
    sys.exit(main())
