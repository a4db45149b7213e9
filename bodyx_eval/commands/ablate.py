"""`bodyx-eval ablate DIR [DIR ...] --out reports/NAME`: every attribute subset × every
classifier × every dataset, written as tables, claims and figures."""
from __future__ import annotations

import argparse
import sys

from bodyx.cli import int_in, seed_arg
from bodyx_eval.commands import table_options
from bodyx_eval.commands.choices import (DEFAULT_ATTRIBUTES, DEFAULT_CENTRE, DEFAULT_MIN_VALID, FAILURE_POLICIES,
                                         NORMALIZATIONS, attribute_names, classifier_names, reader_formats)
from bodyx_eval.commands.table_options import FRAMES, POLICY_HELP, WORKERS


def register(subparsers: argparse._SubParsersAction) -> None:
    p = table_options.add_report_command(
        subparsers, "ablate", "every attribute subset x classifier x dataset -> ablation.csv/.md, claims.md, figures",
        __doc__, "reports/paper")
    p.add_argument("--attributes", nargs="+", default=list(DEFAULT_ATTRIBUTES), metavar="NAME",
                   help=f"attributes to combine (default: the paper's four, match_failure and the unfiltered matchers' "
                        f"disparities, each standing in for disparity in the paper's sets: "
                        f"{' '.join(DEFAULT_ATTRIBUTES)}); valid: {', '.join(attribute_names())}")
    p.add_argument("--classifiers", nargs="+", default=None, metavar="NAME",
                   help=f"classifiers (default: all): {', '.join(classifier_names())}")
    table_options.register(p, quantizer_help="posture quantizer: a name (grid, kmeans) or a JSON object, "
                                             "e.g. '{\"name\": \"grid\", \"bins\": [16, 10]}'")
    # no argparse choices/type: the settings check the value, so a bad one is one error line (exit 2)
    p.add_argument("--failure-policy", nargs="+", default=list(FAILURE_POLICIES),
                   dest="failure_policies", metavar="POLICY",
                   help=f"what a failed measurement (stereo match) contributes to the variance; each is "
                        f"evaluated (default: all of {', '.join(FAILURE_POLICIES)}): {POLICY_HELP}")
    p.add_argument("--normalization", nargs="+", default=list(NORMALIZATIONS), choices=NORMALIZATIONS,
                   dest="normalizations", metavar="NAME",
                   help=f"log-variance scalings; the first is primary (every classifier), the others run "
                        f"the paper's mixture only (default: {' '.join(NORMALIZATIONS)})")
    p.add_argument("--min-valid", type=int_in(1, 10**9, "a number of visits"), default=DEFAULT_MIN_VALID,
                   help="failure policy 'exclude': a cell with fewer valid visits has no value "
                        f"(default {DEFAULT_MIN_VALID})")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="classifiers' random_state and CV folds (no failure policy draws anything)")
    p.add_argument("--max-frames", type=FRAMES, default=None, help="use only the first N frames of each dataset")
    p.add_argument("--episodes", type=int_in(1, 10**6, "a number of episodes"), default=None, metavar="K",
                   dest="first_episodes",
                   help="use only the first K episodes (world changes) of each dataset")
    p.add_argument("--centre", type=int_in(2, 64, "a side in pixels"), default=DEFAULT_CENTRE, metavar="PX",
                   help=f"side of the centre region the attributes and the truth use (default {DEFAULT_CENTRE}, "
                        f"the paper's)")
    p.add_argument("--workers", type=WORKERS, default=None, help="parallel datasets (default: one per core)")
    p.add_argument("--format", choices=reader_formats(), default="parquet", dest="shard_format",
                   help="shard format to read where a dataset has both (default: parquet); "
                        "cached cell tables are kept per format")
    p.add_argument("--rebuild", action="store_true", help="recompute cached cell tables")
    p.add_argument("--report-only", action="store_true",
                   help="score nothing: write the report in --out again from its ablation.csv, run.json and "
                        "cached tables, with the current statistics and report code (the datasets are not read)")
    p.add_argument("--rescore", action="store_true",
                   help="read no dataset: score the cached tables that --out's run.json names again with the "
                        "current scoring code and write the report from those rows (a table of another run is "
                        "refused; rows are kept per table under --out/rescore, so an interrupted run resumes)")
    p.add_argument("--figures", choices=("first", "all", "none"), default="first",
                   help="draw the figures of the first dataset (default), of every dataset, or none")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # the evaluator loads here, not with the parser: --help and a refused argument answer at once
    from bodyx_eval.report import write_report

    if args.rescore:
        from bodyx_eval.report.rescore import rescore_report
        rescore_report(args.out, workers=args.workers, figures=args.figures)
        print(f"ablate: rescored {args.out / 'ablation.csv'} from its cell tables; wrote {args.out / 'ablation.md'}, "
              f"{args.out / 'claims.md'} (rows kept under {args.out / 'rescore'} can be deleted)", file=sys.stderr)
        return 0
    if args.report_only:
        import json

        from bodyx_eval.ablation import scoring_code_version
        from bodyx_eval.cells import evaluation_code_version
        from bodyx_eval.report import read_report
        from bodyx_eval.report.io import write_text
        result = read_report(args.out)
        made = json.loads((args.out / "run.json").read_text(encoding="utf-8"))
        made_by, rescored = made.get("evaluation_code"), made.get("rescored")
        write_report(result, args.out, figures=args.figures)
        # the rows and tables are the scoring run's: run.json keeps the code that made them
        record = json.loads((args.out / "run.json").read_text(encoding="utf-8"))
        record.update(evaluation_code=made_by, report_only_code=scoring_code_version())
        # the environment the rows were scored under, not the one that rewrote the report
        record.pop("environment", None)
        if made.get("environment"):
            record["environment"] = made["environment"]
        if rescored:   # rows rescored from earlier tables: the record and the header keep saying so
            from bodyx_eval.report.rescore import mark_header
            record.update(rescored=rescored)
            mark_header(args.out, rescored)
        elif made_by and made_by != evaluation_code_version():   # the tables are the scoring run's
            from bodyx_eval.report.rescore import replace_header_code
            replace_header_code(args.out, f"evaluation code {made_by}")
        write_text(args.out / "run.json", json.dumps(record, indent=2, default=str) + "\n")
        print(f"ablate: wrote {args.out / 'ablation.md'}, {args.out / 'claims.md'} again from "
              f"{args.out / 'ablation.csv'}", file=sys.stderr)
        return 0
    from bodyx_eval.ablation import AblationSettings, dataset_dirs_and_labels, run_ablation
    from bodyx_eval.report.io import check_report_dir
    from bodyx_eval.table_settings import CellTableSettings, first_episodes

    table = CellTableSettings(
        attributes=tuple(args.attributes), quantizer=table_options.quantizer_spec(args.quantizer),
        attribute_params=table_options.json_object("--attribute-params", args.attribute_params),
        max_frames=args.max_frames, centre=args.centre, episodes=first_episodes(args.first_episodes),
        min_visits=args.min_visits,
    )
    settings = AblationSettings(
        table=table, classifiers=tuple(args.classifiers or ()), seed=args.seed, prefer_format=args.shard_format,
        failure_policies=tuple(args.failure_policies), normalizations=tuple(args.normalizations),
        min_valid=args.min_valid,
    )
    dataset_dirs_and_labels(args.datasets, "ablate")   # every manifest checked before --out is touched
    check_report_dir(args.out)
    n_subsets = len(settings.scored_subsets())
    print(f"ablate: {len(args.datasets)} dataset(s) x {n_subsets} attribute subsets x "
          f"{len(settings.classifiers)} classifiers x {len(settings.failure_policies)} failure policies x "
          f"{len(settings.normalizations)} normalizations -> {args.out}", file=sys.stderr)
    result = run_ablation(args.datasets, args.out, settings, workers=args.workers, rebuild=args.rebuild)
    write_report(result, args.out, figures=args.figures)
    print(f"ablate: wrote {args.out / 'ablation.md'}, {args.out / 'ablation.csv'}, "
          f"{args.out / 'claims.md'}", file=sys.stderr)
    return 0
