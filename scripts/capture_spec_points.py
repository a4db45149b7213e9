"""Write what every committed sweep spec expands to (tests/data/sweep_points.json), so a
change to how specs are read can be checked against it: `tests/test_spec_schema.py`
asserts that each spec in sweeps/ still gives exactly these points, settings and dataset
addresses. Run it only when a spec's points are meant to change:

    .venv/bin/python scripts/capture_spec_points.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodyx_sweep.spec import load_spec  # noqa: E402
from bodyx_sweep.store import dataset_key  # noqa: E402

OUT = ROOT / "tests" / "data" / "sweep_points.json"


def describe(path: Path) -> dict:
    """A spec's points as text: `repr` keeps tuples, ints, floats and bools apart, which
    JSON would merge (a value 16 and 16.0 resolve alike but label differently)."""
    spec = load_spec(path)
    points = []
    for point in spec.points():
        points.append({
            "label": point.label,
            "values": repr(point.values),
            "generator": repr(point.generator),
            "table_build": repr(point.table_build),
            "failure_policy": point.failure_policy,
            "normalization": point.normalization,
            "settings": repr(spec.settings(point)),
            "dataset_key_seed0_egl": dataset_key(point.generator.config(spec.seeds[0], "egl")),
        })
    return {"preset": spec.preset, "seeds": list(spec.seeds), "fixed": repr(spec.fixed),
            "axes": repr(spec.axes), "swept": [a.name for a in spec.swept], "evaluator": repr(spec.evaluator),
            "points": points}


def main() -> None:
    specs = {p.name: describe(p) for p in sorted((ROOT / "sweeps").glob("*.toml"))}
    OUT.write_text(json.dumps(specs, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT} ({sum(len(s['points']) for s in specs.values())} points of {len(specs)} specs)")


if __name__ == "__main__":
    main()
