"""The sweep spec's schema: the shape, types and sizes a `bodyx-sweep` TOML file may have.

A spec is written by a person, so every model is closed (an unknown key is a typo) and
strict (`"12"` is not a number, `true` is not a count). This module checks the file on
its own; what a value means to the generator or the evaluator (a preset's name, a config
key, a classifier, a centre that fits the image) is checked by `bodyx_sweep.spec`, which
resolves every point through their own validation.

A value a generator key can take is a TOML scalar (string, integer, finite float,
boolean) or a list of them, nested at will; never a table or a date, which no config key
holds (a table inside a list would otherwise reach the generator as an unhashable dict).
Tables of keys are flattened first: `[set.robot] postures = "lattice"` is
`"robot.postures"`.

Sizes are bounded so that a spec is refused in one line instead of expanding into a plan
too large to list: at most `MAX_SEEDS` seeds, each a seed numpy and scikit-learn take
(0..2**32-1), and at most `MAX_POINTS` values on one axis (the sweep bounds the product).
"""
from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BeforeValidator, Field, StrictStr, model_validator

from bodyx.cli import SEED_MAX
from bodyx.schema import ClosedModel

MAX_SEEDS = 10_000
"""Seeds of one sweep: more is a typo (`seeds = 100000000`), and each is a dataset per point."""
MAX_POINTS = 10_000
"""Values of one axis, and (checked by `bodyx_sweep.spec`) points of one sweep."""
SWEEP_OWNED = ("seed", "renderer", "formats")
"""Generator keys the sweep sets itself: the seed from `seeds`, the renderer from
`--renderer`, the formats (Parquet, which the evaluator reads)."""


def is_int(value: Any) -> bool:
    """An integer that is not a boolean (TOML's `true` is a bool, never a count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def kind(value: Any) -> str:
    """A value's TOML type, for an error line."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, bool):
        return "a boolean"
    return {int: "an integer", float: "a float", str: "a string"}.get(type(value), f"a {type(value).__name__}")


def frozen_config_value(value: Any) -> Any:
    """A generator value as the sweep keeps it: lists become tuples (points are hashed to
    find shared work). Refuses what no config key takes: a table, a date, a non-finite number."""
    if isinstance(value, list):
        return tuple(frozen_config_value(v) for v in value)
    if isinstance(value, dict):
        raise ValueError(f"expected a value (a string, number, boolean or list), got a table {_short(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"expected a finite number, got {value}")
    if not isinstance(value, (str, int, float, bool)):
        raise ValueError(f"expected a string, number, boolean or list, got {kind(value)} ({value})")
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def axis_values(values: Any) -> tuple[Any, ...]:
    """A generator axis: a non-empty list of distinct config values (distinct as written:
    16 and 16.0 label points differently, so both may be given)."""
    if not isinstance(values, list):
        raise ValueError(f"expected a list of values to sweep, got {kind(values)} {_short(values)}")
    return _distinct(tuple(frozen_config_value(v) for v in values))


def _distinct(values: tuple[Any, ...]) -> tuple[Any, ...]:
    if not values:
        raise ValueError("empty axis; give at least one value")
    if len(values) > MAX_POINTS:
        raise ValueError(f"{len(values)} values; at most {MAX_POINTS} on one axis")
    if len(set(map(repr, values))) != len(values):
        raise ValueError("a value is listed twice")
    return values


def _one_or_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


def _count(value: Any, what: str) -> int:
    if not is_int(value) or value < 1:
        raise ValueError(f"expected {what}, got {kind(value)} {_short(value)}")
    return value


def grid_bins_values(value: Any) -> tuple[int | tuple[int, ...], ...]:
    """`grid_bins`: one count (12), counts to sweep ([8, 12]), or per-joint counts
    ([[16, 10]]: one point whose grid has 16 pan by 10 tilt bins); mixed lists too."""
    out: list[int | tuple[int, ...]] = []
    for v in _one_or_list(value):
        if isinstance(v, list):
            if not v:
                raise ValueError("expected per-joint bin counts, got an empty list")
            out.append(tuple(_count(b, "a positive bin count per joint") for b in v))
        else:
            out.append(_count(v, "a positive bin count, or a list of per-joint counts"))
    return _distinct(tuple(out))


def count_values(value: Any) -> tuple[int, ...]:
    """`centre` (px) and `episodes` (the first k): a positive integer or a list of them."""
    return _distinct(tuple(_count(v, "a positive integer") for v in _one_or_list(value)))


def name_values(value: Any) -> tuple[str, ...]:
    """`failure_policy` and `normalization`: a name or a list of names."""
    names = _one_or_list(value)
    for v in names:
        if not isinstance(v, str):
            raise ValueError(f"expected a name, got {kind(v)} {_short(v)}")
    return _distinct(tuple(names))


def seeds_value(value: Any) -> tuple[int, ...]:
    """`seeds`: a count n (seeds 0..n-1) or a list of distinct seeds."""
    if is_int(value):
        if not 1 <= value <= MAX_SEEDS:
            raise ValueError(f"expected a count in 1..{MAX_SEEDS} or a list of seeds, got {value}")
        return tuple(range(value))
    if not isinstance(value, list) or not value:
        raise ValueError(f"expected a count in 1..{MAX_SEEDS} or a non-empty list of seeds, got {kind(value)} "
                         f"{_short(value)}")
    if len(value) > MAX_SEEDS:
        raise ValueError(f"{len(value)} seeds; at most {MAX_SEEDS}")
    for s in value:
        if not (is_int(s) and 0 <= s <= SEED_MAX):
            raise ValueError(f"expected seeds in 0..{SEED_MAX}, got {kind(s)} {_short(s)}")
    if len(set(value)) != len(value):
        raise ValueError("a seed is listed twice")
    return tuple(value)


ConfigValue = Annotated[Any, BeforeValidator(frozen_config_value)]
AxisValues = Annotated[tuple[Any, ...], BeforeValidator(axis_values)]
Names = Annotated[list[StrictStr], Field(min_length=1)]


class EvaluateSection(ClosedModel):
    """`[evaluate]`: fixed settings (None = the sweep's default) and evaluator axes (a
    list sweeps; None = not swept, or the sweep's default axis)."""

    attributes: Names | None = None
    classifiers: Names | None = None
    subsets: Annotated[list[Names], Field(min_length=1)] | None = None
    seed: Annotated[int, Field(ge=0, le=SEED_MAX)] = 0
    min_valid: Annotated[int, Field(ge=1)] = 5
    grid_bins: Annotated[tuple[Any, ...], BeforeValidator(grid_bins_values)] | None = None
    centre: Annotated[tuple[int, ...], BeforeValidator(count_values)] | None = None
    episodes: Annotated[tuple[int, ...], BeforeValidator(count_values)] | None = None
    failure_policy: Annotated[tuple[str, ...], BeforeValidator(name_values)] | None = None
    normalization: Annotated[tuple[str, ...], BeforeValidator(name_values)] | None = None


class SpecFile(ClosedModel):
    """A whole spec file as written (`bodyx_sweep.spec` turns it into a `SweepSpec`)."""

    preset: StrictStr = "paper"
    seeds: Annotated[tuple[int, ...], BeforeValidator(seeds_value)] = (0,)
    set: dict[str, ConfigValue] = Field(default_factory=dict)
    axes: dict[str, AxisValues] = Field(default_factory=dict)
    evaluate: EvaluateSection = Field(default_factory=EvaluateSection)

    @model_validator(mode="before")
    @classmethod
    def _flatten_tables(cls, data: Any) -> Any:
        """`[set]` and `[axes]` as flat dotted keys, as the generator's `--set` takes them."""
        if isinstance(data, dict):
            data = dict(data)
            for section in ("set", "axes"):
                if isinstance(data.get(section), dict):
                    data[section] = flatten(data[section])
        return data


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys (`{"robot": {"postures": "lattice"}}` ->
    `{"robot.postures": "lattice"}`); a table inside a list stays, to be refused as a value."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat
