"""The test tiers' wall times: what `.ci/run` costs, tier by tier.

    .venv/bin/python benchmarks/test_tiers.py                  # every tier .ci/run runs
    .venv/bin/python benchmarks/test_tiers.py test test-slow   # some of them
    .venv/bin/python benchmarks/test_tiers.py --dry-run        # the commands it would time

Each tier is the Makefile's own recipe (`make -n TIER`, the set-up lines left out, so an
environment already built is not rebuilt inside the timing), run in this checkout. The run is
refused when the working tree has changes (`--allow-dirty` records such a run, marked
`clean: false`): a clean tree is the commit's code, what a fresh clone runs. pytest's cache is
off in every tier (`-p no:cacheprovider`), so no earlier run's failures reorder this one.
Per tier: wall and CPU seconds (getrusage of the children), the peak 1-minute load average
while it ran, and pytest's own summary line (passed / skipped / ...). The README's "Tests"
section quotes the record (scripts/readme_tables.py, block `test-tiers`):
reports/bench/test_tiers.json.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _record import ROOT, code_version, default_out, write_record  # noqa: E402
from job_costs import recipe, run_step  # noqa: E402


def ci_tiers() -> list[str]:
    """The make targets `.ci/run` runs, in its order."""
    text = (ROOT / ".ci" / "run").read_text()
    return re.findall(r"^make ([\w-]+)\s*$", text, re.M)


def tier_commands(tier: str) -> list[str]:
    """`make -n TIER`'s lines that run pytest, with pytest's cache off."""
    lines = [line for line in recipe(tier, []) if " -m pytest" in line]
    if not lines:
        raise SystemExit(f"test_tiers: `make -n {tier}` runs no pytest")
    return [line.replace(" -m pytest", " -m pytest -p no:cacheprovider", 1) for line in lines]


def summary_line(output: str) -> str:
    """pytest's last line: `1474 passed, 10 skipped in 1358.2s` and the like."""
    lines = [line.strip("= ").strip() for line in output.splitlines() if re.search(r"\d+ (passed|failed)", line)]
    return lines[-1] if lines else ""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tiers", nargs="*", help="make targets (default: those .ci/run runs)")
    p.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    p.add_argument("--allow-dirty", action="store_true", help="run with uncommitted changes (clean: false)")
    p.add_argument("--out", type=Path, default=default_out(__file__))
    args = p.parse_args(argv)
    tiers = args.tiers or ci_tiers()
    commands = {t: tier_commands(t) for t in tiers}
    if args.dry_run:
        for tier, lines in commands.items():
            print(f"{tier}: " + " && ".join(lines))
        return 0
    if not code_version()["clean"] and not args.allow_dirty:
        raise SystemExit("test_tiers: the working tree has changes: commit them (the record names a commit), "
                         "or pass --allow-dirty")
    results = {}
    for tier, lines in commands.items():
        print(f"test_tiers: {tier}", file=sys.stderr, flush=True)
        steps = [run_step(line, capture=True) for line in lines]
        results[tier] = {
            "commands": [s["command"] for s in steps],
            "wall_s": round(sum(s["wall_s"] for s in steps), 1), "cpu_s": round(sum(s["cpu_s"] for s in steps), 1),
            "load_avg_peak": max(s["load_avg_peak"] for s in steps),
            "pytest": "; ".join(summary_line(s["output"]) for s in steps),
        }
        print(f"test_tiers: {tier}: {results[tier]['wall_s']:.0f} s ({results[tier]['pytest']})",
              file=sys.stderr, flush=True)
    write_record(args.out, {"tiers": results,   # write_record adds the commit and whether the tree was clean
                            "wall_s": round(sum(r["wall_s"] for r in results.values()), 1)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
