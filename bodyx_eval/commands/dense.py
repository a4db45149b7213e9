"""`bodyx-eval dense DIR [DIR ...] --out reports/NAME/dense`: every patch of every frame
classified by its (posture cell, patch) key; masks scored per pixel against the truth."""
from __future__ import annotations

import argparse
import sys

from bodyx.cli import int_in, seed_arg
from bodyx_eval.commands import table_options
from bodyx_eval.commands.choices import DENSE_CLASSIFIERS, DENSE_MATCHER, FAILURE_POLICIES, MATCHERS, NORMALIZATIONS
from bodyx_eval.commands.table_options import FRAMES, POLICY_HELP, WORKERS

PIXELS = int_in(1, 4096, "a size in pixels")   # the table settings check it against the images


def register(subparsers: argparse._SubParsersAction) -> None:
    p = table_options.add_report_command(
        subparsers, "dense", "dense body image: classify every patch, score masks by IoU -> dense.csv/.md, figures",
        __doc__, "reports/paper/dense")
    p.add_argument("--patch", type=PIXELS, default=8, metavar="PX", help="patch side (default 8, the paper's centre)")
    p.add_argument("--stride", type=PIXELS, default=8, metavar="PX", help="patch spacing (default 8: tiles)")
    p.add_argument("--matcher", default=None, metavar="NAME",
                   help=f"the disparity attribute's stereo matcher, for the dense table and its centre baseline: "
                        f"{', '.join(MATCHERS)} (default {DENSE_MATCHER}; -half matches at half resolution, "
                        f"about 1/8 of the time; `ablate` keeps sgbm)")
    p.add_argument("--classifiers", nargs="+", default=list(DENSE_CLASSIFIERS), metavar="NAME",
                   help=f"classifiers (default: {' '.join(DENSE_CLASSIFIERS)})")
    # no argparse choices/type: the settings check the value, so a bad one is one error line (exit 2)
    p.add_argument("--failure-policy", nargs="+", default=[FAILURE_POLICIES[0]],
                   dest="failure_policies", metavar="POLICY",
                   help=f"failure policies to evaluate (default: the evaluator's primary, {FAILURE_POLICIES[0]}): "
                        f"{POLICY_HELP}")
    p.add_argument("--normalization", default=NORMALIZATIONS[0], choices=NORMALIZATIONS,
                   help=f"log-variance scaling (default {NORMALIZATIONS[0]})")
    table_options.register(p, quantizer_help="posture quantizer, as for `ablate`")
    p.add_argument("--max-fit", type=int_in(1, 10**9, "a number of rows"), default=20_000, metavar="N",
                   help="fit each classifier on at most N rows (seeded sample), score all (default 20000)")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="classifiers' random_state and CV folds (no failure policy draws anything)")
    p.add_argument("--max-frames", type=FRAMES, default=None, help="use only the first N frames of each dataset")
    p.add_argument("--workers", type=WORKERS, default=None, help="parallel datasets (default: one per core)")
    p.add_argument("--rebuild", action="store_true", help="recompute cached tables")
    p.add_argument("--no-figures", action="store_true", help="write dense.csv and dense.md only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bodyx.progress import stage   # the evaluator loads here, not with the parser
    from bodyx_eval.ablation import dataset_dirs_and_labels
    from bodyx_eval.attributes import PAPER_ATTRIBUTES
    from bodyx_eval.dense.evaluate import DenseSettings, dense_attribute_params
    from bodyx_eval.dense.report import few_cells_lines, write_dense_report   # matplotlib loads for this command only
    from bodyx_eval.dense.run import run_dense
    from bodyx_eval.report.io import check_report_dir
    from bodyx_eval.table_settings import DenseTableSettings

    table = DenseTableSettings(
        attributes=tuple(PAPER_ATTRIBUTES), quantizer=table_options.quantizer_spec(args.quantizer),
        attribute_params=dense_attribute_params(
            table_options.json_object("--attribute-params", args.attribute_params), args.matcher),
        max_frames=args.max_frames, patch=args.patch, stride=args.stride, min_visits=args.min_visits,
    )
    settings = DenseSettings(
        table=table, classifiers=tuple(args.classifiers), failure_policies=tuple(args.failure_policies),
        normalization=args.normalization, seed=args.seed, max_fit=args.max_fit,
    )
    dataset_dirs_and_labels(args.datasets, "dense")   # every manifest checked before --out is touched
    check_report_dir(args.out)
    print(f"dense: {len(args.datasets)} dataset(s), {args.patch}px patches every {args.stride}px, "
          f"disparity matcher {table.attribute_params['disparity']['matcher']}, "
          f"{len(settings.classifiers)} classifiers x {len(settings.failure_policies)} failure policies -> {args.out}",
          file=sys.stderr)
    result = run_dense(args.datasets, args.out, settings, workers=args.workers, rebuild=args.rebuild)
    for line in few_cells_lines(result):
        print(line, file=sys.stderr)
    with stage("dense: writing dense.csv, dense.md" + ("" if args.no_figures else " and figures")):
        write_dense_report(result, args.out, figures=not args.no_figures)
    print(f"dense: wrote {args.out / 'dense.md'}, {args.out / 'dense.csv'}", file=sys.stderr)
    return 0
