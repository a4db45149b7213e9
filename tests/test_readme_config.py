"""The README's config table against the schema defaults (bodyx/schema/config.py): every
key is listed, and every default it states is the code's."""
from __future__ import annotations

import re

from conftest import ROOT
from generate.config import GeneratorConfig, valid_keys

NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")


def table_rows() -> list[tuple[list[str], str]]:
    """(keys, default cell) of each row of the README's config table."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### The config (every key, with its default)", 1)[1].split("\n\n", 2)[1]
    rows = []
    for line in section.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows.append((re.findall(r"`([\w.]+)`", cells[0]), cells[1]))
    return rows


def default(key: str):
    value = GeneratorConfig()
    for name in key.split("."):
        value = getattr(value, name)
    return value


def scalars(value) -> list:
    return [x for v in value for x in scalars(v)] if isinstance(value, (tuple, list)) else [value]


def numbers_in(cell: str) -> list[float]:
    cell = cell.replace("−", "-")
    cell = re.sub(r"±\s*(\d+(?:\.\d+)?)", r"-\1, \1", cell)   # ±0.9 is the range -0.9 … 0.9
    return [float(x) for x in NUMBER.findall(cell)]


def test_every_config_key_is_in_the_table():
    listed = {k for keys, _ in table_rows() for k in keys}
    assert set(valid_keys()) - {"preset"} <= listed, sorted(set(valid_keys()) - listed)
    assert listed <= set(valid_keys()), sorted(listed - set(valid_keys()))


def test_every_stated_default_is_the_codes():
    for keys, cell in table_rows():
        values = [v for k in keys for v in scalars(default(k))]
        numbers = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        assert numbers_in(cell) == numbers, (keys, cell, values)
        for v in values:
            if isinstance(v, bool):
                assert str(v).lower() in cell, (keys, cell, v)
            elif isinstance(v, str):
                assert v in cell, (keys, cell, v)


def test_the_readme_states_the_order_the_code_applies():
    """README and `--help` say: preset < --config file < flags < --set (the code's order is
    tests/test_config_schema.py::test_the_order_is_preset_file_flags_set)."""
    from generate.cli import build_parser

    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert "preset < `--config` file < flags (`--seed`, `--episodes`, …) < `--set`" in text
    assert "`--set episodes=2 --episodes 1` makes 2 episodes" in text
    assert "--preset < --config FILE < the flags above < --set" in " ".join(build_parser().format_help().split())
