"""Write tests/data/config_dicts.json: `json.dumps(to_dict(build_config(...)), sort_keys=True)`
for every preset and a set of override mixes, as the config code makes them at the time
this is run.

It was run once, before the config moved from dataclasses to pydantic
(bodyx/schema/config.py), so the file holds the old code's bytes: `config_hash` and the
sweep store's `dataset_key` hash exactly these strings, and tests/test_config_schema.py
checks that today's code still makes them. Rerun it only on purpose (a change that is
meant to give every dataset a new identity).

    .venv/bin/python tests/data/make_config_fixture.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from generate.config import PRESETS, build_config, to_dict  # noqa: E402

# (name, file_values, overrides): typed values as a TOML file or a sweep gives them,
# strings as `--set KEY=VALUE` gives them; ints where floats are expected on purpose.
MIXES: list[tuple[str, dict, dict]] = [
    ("defaults", {}, {}),
    ("sweep-seed3-egl", {}, {"seed": 3, "renderer": "egl", "formats": ["parquet"]}),
    ("sweep-seed1-tiny", {}, {"seed": 1, "renderer": "tiny", "formats": ["parquet"]}),
    ("set-strings", {}, {"world.n_objects": "40", "texture.saturation": "1", "robot.pan_range": "-0.5,0.5",
                         "camera.baseline": "0.1", "formats": "parquet,mcap", "world.light_change": "false"}),
    ("typed-ints-for-floats", {}, {"texture.fine_element_px": 3, "world.room_size": [9, 7],
                                                "world.base_travel": 2, "noise.sensor_sigma": 0}),
    ("lattice", {"robot.postures": "lattice", "robot.lattice": [6, 4], "robot.gaze_jitter_px": 5.0}, {}),
    ("file-then-set", {"episodes": 1, "camera.width": 48, "camera.height": 36},
     {"camera.width": "64", "frame_period_ns": "50000000"}),
]


def cases() -> dict[str, str]:
    out = {}
    for preset in PRESETS:
        for name, file_values, overrides in MIXES:
            cfg = build_config(preset, file_values, overrides)
            out[f"{preset}/{name}"] = json.dumps(to_dict(cfg), sort_keys=True)
        # unsorted too: the manifest (and a shard's embedded header) keeps the field order
        out[f"{preset}/defaults/field-order"] = json.dumps(to_dict(build_config(preset)))
    return out


if __name__ == "__main__":
    target = Path(__file__).with_name("config_dicts.json")
    target.write_text(json.dumps({"mixes": [[n, f, o] for n, f, o in MIXES], "dumps": cases()},
                                 indent=1, sort_keys=True) + "\n")
    print(f"wrote {target}")
