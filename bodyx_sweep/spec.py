"""A sweep spec (TOML): the base scene, the axes to vary, the seeds, what to score.

    preset = "paper"                 # base preset
    seeds = 5                        # a count (0..n-1) or a list
    [set]                            # generator config keys fixed at every point
    "robot.postures" = "lattice"
    [axes]                           # generator axes: any config key (or `preset`) -> values
    "robot.gaze_jitter_px" = [0, 4, 8, 16, 31]
    [evaluate]                       # what to score; a list under an axis name sweeps it
    classifiers = ["paper", "gmm-map", "lda-oracle", "forest-oracle", "chance"]
    subsets = [["disparity"], ["luminance"]]   # default: every set the claims C1-C4 need
    failure_policy = ["zero", "exclude", "random"]   # also random@W (W > 0 px), e.g. "random@16"
    grid_bins = 12                   # a list of counts sweeps; a per-joint pair is [[16, 10]]

Every point is one value per axis (the product of all axes). The whole spec is checked
here, every generator point resolved through the generator's own config
(`generate.config.build_config`) and every evaluator point through `AblationSettings`,
so a bad spec is one `SpecError` line before any task runs.
"""
from __future__ import annotations

import itertools
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bodyx_eval.ablation import AblationSettings
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.errors import BodyxError
from bodyx_eval.table_settings import DEFAULT_CENTRE, CellTableSettings, first_episodes
from bodyx_eval.variance import FAILURE_POLICIES, FAILURE_POLICY_FORMAT, NORMALIZATIONS, is_failure_policy
from generate.config import PRESETS, ConfigError, GeneratorConfig, build_config, flatten


class SpecError(BodyxError):
    """A bad sweep spec: the message names the file, the key and what was expected."""


TOP_LEVEL = ("preset", "seeds", "set", "axes", "evaluate")
EVALUATOR_AXES = ("grid_bins", "centre", "episodes", "failure_policy", "normalization")
"""Evaluator settings a spec may sweep; they need no new data. `episodes` = score the
first k episodes (world changes) of each dataset."""
EVALUATOR_FIXED = ("attributes", "classifiers", "subsets", "seed", "min_valid")
DEFAULT_EVALUATOR = {"failure_policy": list(FAILURE_POLICIES), "normalization": [NORMALIZATIONS[0]]}
CLAIM_SUBSETS: tuple[tuple[str, ...], ...] = (
    *((a,) for a in PAPER_ATTRIBUTES),
    *itertools.combinations(PAPER_ATTRIBUTES, 2),
    tuple(PAPER_ATTRIBUTES),
)
"""Every attribute set the claims read: the four alone, every pair (C4 against the best
pair), and all four."""
DEFAULT_CLASSIFIERS = ("paper", "gmm-map", "lda-oracle", "forest-oracle", "chance")
DEFAULT_ATTRIBUTES = (*PAPER_ATTRIBUTES, "match_failure")
"""A sweep's attributes unless its spec names them: the paper's four (disparity from the filtered
SGBM, whose failure policy is an evaluator axis) and match_failure. A spec that lists
`disparity_bm` or `disparity_sgbm` scores them too, in the subsets it names."""


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple[Any, ...]
    kind: str   # "generate" or "evaluate"


@dataclass(frozen=True)
class GeneratorPoint:
    """One resolved generator config (without the seed): what a dataset is made from."""

    preset: str
    overrides: tuple[tuple[str, Any], ...]   # the spec's `set` and this point's axis values

    def config(self, seed: int, renderer: str) -> GeneratorConfig:
        values = {**dict(self.overrides), "seed": seed, "renderer": renderer, "formats": ["parquet"]}
        return build_config(self.preset, overrides=values)


@dataclass(frozen=True)
class Point:
    """One value per axis; `values` in axis order."""

    values: tuple[tuple[str, Any], ...]
    generator: GeneratorPoint
    table_build: tuple[tuple[str, Any], ...]   # grid_bins, centre, episodes of this point
    failure_policy: str
    normalization: str

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={_text(v)}" for k, v in self.values) or "base"


@dataclass(frozen=True)
class SweepSpec:
    path: Path
    preset: str
    seeds: tuple[int, ...]
    fixed: tuple[tuple[str, Any], ...]
    axes: tuple[Axis, ...]
    evaluator: dict[str, Any] = field(default_factory=dict)   # fixed evaluator values

    @property
    def swept(self) -> tuple[Axis, ...]:
        """The axes with more than one value: what the figures plot."""
        return tuple(a for a in self.axes if len(a.values) > 1)

    def points(self) -> Iterator[Point]:
        for combo in itertools.product(*(a.values for a in self.axes)):
            values = tuple((a.name, v) for a, v in zip(self.axes, combo))
            gen = {k: v for (k, v), a in zip(values, self.axes) if a.kind == "generate"}
            ev = {k: v for (k, v), a in zip(values, self.axes) if a.kind == "evaluate"}
            preset = gen.pop("preset", self.preset)
            overrides = tuple(sorted({**dict(self.fixed), **gen}.items()))
            table = tuple((k, ev[k]) for k in ("grid_bins", "centre", "episodes") if k in ev)
            yield Point(values, GeneratorPoint(preset, overrides), table, ev["failure_policy"], ev["normalization"])

    def settings(self, point: Point) -> AblationSettings:
        """The evaluator settings of one point, as `bodyx-eval ablate` would build them."""
        e, build = self.evaluator, dict(point.table_build)
        bins = build.get("grid_bins")
        table = CellTableSettings(
            attributes=tuple(e["attributes"]), quantizer="grid" if bins is None else {"name": "grid", "bins": bins},
            centre=build.get("centre", DEFAULT_CENTRE), episodes=first_episodes(build.get("episodes")),
        )
        return AblationSettings(
            table=table, classifiers=tuple(e["classifiers"]), seed=e["seed"], min_valid=e["min_valid"],
            subsets=tuple(tuple(s) for s in e["subsets"]),
            failure_policies=(point.failure_policy,), normalizations=(point.normalization,),
        )


def cell_value(v: Any) -> Any:
    """An axis value as a table cell: a tuple (a per-joint pair) as `12x8`, else itself."""
    return "x".join(map(str, v)) if isinstance(v, tuple) else v


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (list, tuple)):
        return "x".join(_text(x) for x in v)
    return str(v)



def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a spec file; every problem is one SpecError naming file and key."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SpecError(f"sweep spec '{path}' does not exist") from None
    except IsADirectoryError:
        raise SpecError(f"sweep spec '{path}' is a directory; expected a TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"sweep spec '{path}': not valid TOML ({exc})") from None
    return parse_spec(data, path)


def parse_spec(data: dict[str, Any], path: Path = Path("<spec>")) -> SweepSpec:
    def fail(key: str, what: str) -> SpecError:
        return SpecError(f"sweep spec '{path}': {key}: {what}")

    unknown = sorted(set(data) - set(TOP_LEVEL))
    if unknown:
        raise fail(unknown[0], f"unknown key; valid top-level keys: {', '.join(TOP_LEVEL)}")
    preset = data.get("preset", "paper")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise fail("preset", f"expected one of {', '.join(PRESETS)}, got {preset!r}")
    seeds = _seeds(data.get("seeds", 1), fail)
    for section in ("set", "axes", "evaluate"):
        if not isinstance(data.get(section, {}), dict):
            raise fail(section, "expected a table of keys")
    fixed = {k: _freeze(v) for k, v in flatten(data.get("set", {})).items()}
    for key in ("seed", "renderer", "formats", "preset"):
        if key in fixed:
            raise fail(f"set.{key}", "is set by the sweep itself (use `seeds`, `preset` or an axis)")
    axes = []
    for key, values in flatten(data.get("axes", {})).items():
        if key in ("seed", "renderer", "formats"):
            raise fail(f"axes.{key}", "cannot be swept (use `seeds` for seeds)")
        axes.append(Axis(key, _values(f"axes.{key}", values, fail), "generate"))
    evaluator, ev_axes = _evaluator(data.get("evaluate", {}), fail)
    spec = SweepSpec(path, preset, seeds, tuple(sorted(fixed.items())), (*axes, *ev_axes), evaluator)
    _check_points(spec, fail)
    return spec


def _seeds(value: Any, fail) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise fail("seeds", f"expected a count >= 1 or a list of seeds, got {value}")
        return tuple(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                 for s in value):
        if len(set(value)) != len(value):
            raise fail("seeds", "a seed is listed twice")
        return tuple(value)
    raise fail("seeds", f"expected a count >= 1 or a non-empty list of non-negative integers, got {value!r}")


def _freeze(value: Any) -> Any:
    """Lists become tuples, so points are hashable (shared work is found by equality)."""
    return tuple(_freeze(v) for v in value) if isinstance(value, list) else value


def _values(key: str, values: Any, fail) -> tuple[Any, ...]:
    if not isinstance(values, list):
        raise fail(key, f"expected a list of values to sweep, got {values!r}")
    if not values:
        raise fail(key, "empty axis; give at least one value")
    frozen = tuple(_freeze(v) for v in values)
    if len(set(map(repr, frozen))) != len(frozen):
        raise fail(key, "a value is listed twice")
    return frozen


def _evaluator(section: dict[str, Any], fail) -> tuple[dict[str, Any], list[Axis]]:
    unknown = sorted(set(section) - set(EVALUATOR_AXES) - set(EVALUATOR_FIXED))
    if unknown:
        raise fail(f"evaluate.{unknown[0]}", "unknown key; valid: "
                   + ", ".join((*EVALUATOR_FIXED, *EVALUATOR_AXES)))
    fixed = {"attributes": list(section.get("attributes", DEFAULT_ATTRIBUTES)),
             "classifiers": list(section.get("classifiers", DEFAULT_CLASSIFIERS)),
             "subsets": section.get("subsets", [list(s) for s in CLAIM_SUBSETS]),
             "seed": section.get("seed", 0), "min_valid": section.get("min_valid", 5)}
    for key in ("attributes", "classifiers"):
        if not fixed[key] or not all(isinstance(v, str) for v in fixed[key]):
            raise fail(f"evaluate.{key}", f"expected a non-empty list of names, got {section.get(key)!r}")
    subsets = fixed["subsets"]
    if not isinstance(subsets, list) or not subsets or not all(
            isinstance(s, list) and s and all(isinstance(a, str) for a in s) for s in subsets):
        raise fail("evaluate.subsets", "expected a non-empty list of attribute lists, e.g. [[\"disparity\"]]")
    for key in ("seed", "min_valid"):
        if not isinstance(fixed[key], int) or isinstance(fixed[key], bool):
            raise fail(f"evaluate.{key}", f"expected an integer, got {fixed[key]!r}")
    axes = []
    for key in EVALUATOR_AXES:
        value = section.get(key, DEFAULT_EVALUATOR.get(key))
        if value is None:
            continue
        if key == "grid_bins" and isinstance(value, list) and value and all(isinstance(v, list) for v in value):
            values = _values(f"evaluate.{key}", value, fail)
        else:
            values = _values(f"evaluate.{key}", value if isinstance(value, list) else [value], fail)
        allowed = {"failure_policy": (is_failure_policy, FAILURE_POLICY_FORMAT),   # random@W too
                   "normalization": (NORMALIZATIONS.__contains__, ", ".join(NORMALIZATIONS))}.get(key)
        for v in values:
            if allowed and not allowed[0](v):
                raise fail(f"evaluate.{key}", f"expected one of {allowed[1]}, got {v!r}")
            ints = v if isinstance(v, tuple) and key == "grid_bins" else (v,)
            if not allowed and not all(isinstance(i, int) and not isinstance(i, bool) and i >= 1 for i in ints):
                raise fail(f"evaluate.{key}", f"expected positive integers, got {v!r}")
        axes.append(Axis(key, values, "evaluate"))
    return fixed, axes


def _check_points(spec: SweepSpec, fail) -> None:
    """Resolve every point before anything runs: the generator's and the evaluator's own
    checks give the message, prefixed with the spec file."""
    seen = set()
    for point in spec.points():
        gen = point.generator
        if gen not in seen:
            seen.add(gen)
            try:
                gen.config(spec.seeds[0], "auto")
            except ConfigError as exc:
                raise SpecError(f"sweep spec '{spec.path}': point {point.label}: {exc}") from None
        try:
            spec.settings(point)
        except BodyxError as exc:
            raise SpecError(f"sweep spec '{spec.path}': point {point.label}: {exc}") from None
