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

Every point is one value per axis (the product of all axes). The file's shape and types
are the schema's (`bodyx.schema.spec`: closed, strict, sizes bounded); the rest is
checked here against the whole plan (`check_plan`): every generator point resolved
through the generator's own config (`generate.config.build_config`), every evaluator
point through `AblationSettings`, and each pair by what the evaluator will ask of that
point's data (episodes, varying joints, image size). So a bad spec is one `SpecError`
line before any task runs or any directory is made.
"""
from __future__ import annotations

import itertools
import math
import stat
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from bodyx.schema import problems
from bodyx.schema.spec import MAX_POINTS, SWEEP_OWNED, EvaluateSection, SpecFile
from bodyx_eval.ablation import AblationSettings
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.attributes.base import CentreRegion
from bodyx_eval.errors import BodyxError
from bodyx_eval.quantizer import DEFAULT_VARYING_TOL
from bodyx_eval.table_settings import DEFAULT_CENTRE, CellTableSettings, first_episodes
from bodyx_eval.variance import FAILURE_POLICIES, FAILURE_POLICY_FORMAT, NORMALIZATIONS, is_failure_policy
from generate.camera import intrinsics
from generate.config import ConfigError, GeneratorConfig, build_config, PRESETS
from generate.robot import ARM_JOINTS


class SpecError(BodyxError):
    """A bad sweep spec: the message names the file, the key and what was expected."""


TOP_LEVEL = ("preset", "seeds", "set", "axes", "evaluate")
EVALUATOR_AXES = ("grid_bins", "centre", "episodes", "failure_policy", "normalization")
"""Evaluator settings a spec may sweep; they need no new data. `episodes` = score the
first k episodes (world changes) of each dataset."""
EVALUATOR_FIXED = ("attributes", "classifiers", "subsets", "seed", "min_valid")
DEFAULT_EVALUATOR = {"failure_policy": list(FAILURE_POLICIES), "normalization": [NORMALIZATIONS[0]]}
MAX_DATASETS = 10_000
"""Datasets (generator points x seeds) of one sweep: each is a render of minutes."""
MAX_SPEC_BYTES = 1 << 20
MAX_DEPTH = 16
"""Nesting of lists and tables in a spec, the file's own table counted (the deepest
setting, `[evaluate] grid_bins = [[16, 10]]`, is 4 deep)."""
MAX_CELL_ID = 2**63 - 1
"""The grid's cells are numbered by a 64-bit integer (numpy's ravel_multi_index)."""
MAX_SCORES = 100_000
"""Score tasks (points x seeds) of one sweep: the plan lists each before anything runs."""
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
    _settings: dict[tuple, AblationSettings] = field(default_factory=dict, init=False, repr=False, compare=False)
    """`settings` of each evaluator point, built once: a sweep asks for them per table and
    per score task, up to 100,000 times."""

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
        """The evaluator settings of one point, as `bodyx-eval ablate` would build them
        (built once per evaluator point: settings are frozen values)."""
        key = (point.table_build, point.failure_policy, point.normalization)
        if key not in self._settings:
            self._settings[key] = self._build_settings(point)
        return self._settings[key]

    def _build_settings(self, point: Point) -> AblationSettings:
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
    """Read and check a spec file; every problem is one SpecError naming file and key.
    Only a regular file of at most `MAX_SPEC_BYTES` is read (a FIFO or /dev/zero would
    never end)."""
    path = Path(path)
    try:
        # checked before open, which blocks on a FIFO until someone writes to it
        if path.exists() and not path.is_dir() and not stat.S_ISREG(path.stat().st_mode):
            raise SpecError(f"sweep spec '{path}' is not a regular file; expected a TOML file")
        with open(path, "rb") as f:
            raw = f.read(MAX_SPEC_BYTES + 1)
    except FileNotFoundError:
        raise SpecError(f"sweep spec '{path}' does not exist") from None
    except IsADirectoryError:
        raise SpecError(f"sweep spec '{path}' is a directory; expected a TOML file") from None
    except (NotADirectoryError, PermissionError) as exc:
        raise SpecError(f"sweep spec '{path}' cannot be read ({exc.strerror})") from None
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError(f"sweep spec '{path}' is larger than {MAX_SPEC_BYTES} bytes; a spec is a short TOML file")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"sweep spec '{path}': not valid TOML ({exc})") from None
    except RecursionError:
        raise SpecError(f"sweep spec '{path}': not valid TOML (nested too deeply)") from None
    return parse_spec(data, path)


def nesting_depth(data: Any) -> int:
    """How deeply lists and tables nest in `data` (a scalar is 0), found without recursion,
    so that no depth reaches Python's recursion limit."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, (list, dict)):
            deepest = max(deepest, depth + 1)
            stack.extend((v, depth + 1) for v in (value.values() if isinstance(value, dict) else value))
    return deepest


def parse_spec(data: dict[str, Any], path: Path = Path("<spec>")) -> SweepSpec:
    """A spec from its TOML data: the schema (`bodyx.schema.spec`), then the sweep's own
    rules, then every point of the plan resolved and checked (`check_plan`)."""
    def fail(key: str, what: str) -> SpecError:
        return SpecError(f"sweep spec '{path}': {key}: {what}")

    if nesting_depth(data) > MAX_DEPTH:
        raise SpecError(f"sweep spec '{path}': lists and tables nest more than {MAX_DEPTH} deep; "
                        "no setting needs that")
    try:
        raw = SpecFile.model_validate(data)
    except ValidationError as exc:
        raise SpecError(f"sweep spec '{path}': {one_line(schema_problems(exc))}") from None
    if raw.preset not in PRESETS:
        raise fail("preset", f"expected one of {', '.join(PRESETS)}, got {raw.preset!r}")
    for key in (*SWEEP_OWNED, "preset"):
        if key in raw.set:
            raise fail(f"set.{key}", "is set by the sweep itself (use `seeds`, `preset` or an axis)")
    for key in SWEEP_OWNED:
        if key in raw.axes:
            raise fail(f"axes.{key}", "cannot be swept (use `seeds` for seeds)")
    axes = [Axis(key, values, "generate") for key, values in raw.axes.items()]
    evaluator, ev_axes = _evaluator(raw.evaluate)
    for axis in ev_axes:
        known, valid = {"failure_policy": (is_failure_policy, FAILURE_POLICY_FORMAT),   # random@W too
                        "normalization": (NORMALIZATIONS.__contains__, ", ".join(NORMALIZATIONS))}.get(
                            axis.name, (None, ""))
        bad = [v for v in axis.values if known is not None and not known(v)]
        if bad:
            raise fail(f"evaluate.{axis.name}", f"expected one of {valid}, got {bad[0]!r}")
    spec = SweepSpec(path, raw.preset, raw.seeds, tuple(sorted(raw.set.items())), (*axes, *ev_axes), evaluator)
    _check_size(spec, fail)
    check_plan(spec)
    return spec


def schema_problems(exc: ValidationError) -> list[str]:
    """The schema's problems, one per field (`bodyx.schema.problems`); an unknown key also
    lists the keys valid where it stands, since it is most often a typo of one of them."""
    lines = problems(exc)
    for i, error in enumerate(exc.errors()):
        if error["type"] == "extra_forbidden" and len(error["loc"]) in (1, 2):
            valid = TOP_LEVEL if len(error["loc"]) == 1 else (*EVALUATOR_FIXED, *EVALUATOR_AXES)
            lines[i] += f"; valid{' top-level' if len(error['loc']) == 1 else ''} keys: {', '.join(valid)}"
    return lines


def one_line(lines: list[str]) -> str:
    """A validation's problems as the one line a refusal prints: the first two, and how
    many more there are."""
    head = "; ".join(lines[:2])
    return head + (f" (and {len(lines) - 2} more)" if len(lines) > 2 else "")


def _evaluator(section: EvaluateSection) -> tuple[dict[str, Any], list[Axis]]:
    """The fixed evaluator values (the defaults filled in) and the evaluator axes, in
    `EVALUATOR_AXES` order; failure policies and normalizations are always axes."""
    fixed = {"attributes": list(section.attributes or DEFAULT_ATTRIBUTES),
             "classifiers": list(section.classifiers or DEFAULT_CLASSIFIERS),
             "subsets": section.subsets if section.subsets is not None else [list(s) for s in CLAIM_SUBSETS],
             "seed": section.seed, "min_valid": section.min_valid}
    axes = []
    for key in EVALUATOR_AXES:
        values = getattr(section, key)
        if values is None and key in DEFAULT_EVALUATOR:
            values = tuple(DEFAULT_EVALUATOR[key])
        if values is not None:
            axes.append(Axis(key, values, "evaluate"))
    return fixed, axes


def _check_size(spec: SweepSpec, fail) -> None:
    """Refuse a plan too large to list (counted from the axes, before any point is made):
    a typo like `seeds = 100000000` is one line, not a plan that never finishes."""
    n_points = math.prod(len(a.values) for a in spec.axes)
    n_generators = math.prod(len(a.values) for a in spec.axes if a.kind == "generate")
    n_seeds = len(spec.seeds)
    if n_points > MAX_POINTS:
        raise fail("axes", f"{n_points} points (the product of the axes); at most {MAX_POINTS} in one sweep")
    if n_generators * n_seeds > MAX_DATASETS:
        raise fail("seeds", f"{n_generators} generator point(s) x {n_seeds} seed(s) = {n_generators * n_seeds} "
                            f"datasets; at most {MAX_DATASETS} in one sweep")
    if n_points * n_seeds > MAX_SCORES:
        raise fail("seeds", f"{n_points} point(s) x {n_seeds} seed(s) = {n_points * n_seeds} score tasks; "
                            f"at most {MAX_SCORES} in one sweep")


def check_plan(spec: SweepSpec) -> None:
    """Resolve every point of the plan before anything runs or is created, so a setting
    that would fail on the data fails here instead, after no render: each generator point
    through the generator's own config, each evaluator point through `AblationSettings`,
    and each pair of them by what the evaluator will ask of that point's dataset (the
    first k episodes exist, a per-joint grid has one count per varying joint, the centre
    region and every attribute's margins fit the image). Raises the first problem as a
    SpecError naming the point."""
    configs: dict[GeneratorPoint, GeneratorConfig] = {}
    settings: dict[tuple, AblationSettings] = {}
    checked: set[tuple] = set()
    for point in spec.points():
        where = f"sweep spec '{spec.path}': point {point.label}"
        gen = point.generator
        if gen not in configs:
            try:
                configs[gen] = gen.config(spec.seeds[0], "auto")
            except ConfigError as exc:
                raise SpecError(f"{where}: {exc}") from None
        ev = (point.table_build, point.failure_policy, point.normalization)
        if ev not in settings:
            try:
                settings[ev] = spec.settings(point)
            except BodyxError as exc:
                raise SpecError(f"{where}: {exc}") from None
        if (gen, point.table_build) not in checked:
            checked.add((gen, point.table_build))
            problem = table_problem(configs[gen], settings[ev].table)
            if problem:
                raise SpecError(f"{where}: {problem}")


def table_problem(cfg: GeneratorConfig, table: CellTableSettings) -> str | None:
    """What building `table` on the dataset `cfg` makes would refuse, found from the config
    alone (None: nothing), worded with the spec key to change."""
    if table.episodes is not None and len(table.episodes) > cfg.episodes:
        return (f"evaluate.episodes: the first {len(table.episodes)} episodes, but this point's datasets have "
                f"{cfg.episodes} (config key 'episodes')")
    bins = table.quantizer.get("bins") if isinstance(table.quantizer, dict) else None
    if bins is not None:
        n_varying = varying_joints(cfg)
        if isinstance(bins, (list, tuple)) and len(bins) != n_varying:
            return (f"evaluate.grid_bins: {len(bins)} per-joint bin counts {list(bins)}, but {n_varying} joints "
                    f"vary in this point's datasets (the 2 head joints"
                    f"{', and the 4 arm joints with robot.arm_moves' if cfg.robot.arm_moves else ''}); "
                    f"give {n_varying} counts or one")
        cells = math.prod(bins) if isinstance(bins, (list, tuple)) else bins ** n_varying
        if cells > MAX_CELL_ID:
            return (f"evaluate.grid_bins: {bins} bins over {n_varying} varying joints make {cells} posture cells; "
                    f"a cell id is a 64-bit integer (at most {MAX_CELL_ID})")
    cameras = camera_record(cfg)
    try:
        region = CentreRegion.centred(cfg.camera.width, cfg.camera.height, table.centre)
        CentreRegion.centred(cfg.camera.width, cfg.camera.height, table.mean_patch)
        for attribute in table.make_attributes():
            attribute.prepare(cameras, region)
    except (BodyxError, ValueError) as exc:
        return f"evaluate.centre = {table.centre} on a {cfg.camera.width}x{cfg.camera.height} image: {exc}"
    return None


def varying_joints(cfg: GeneratorConfig, tol: float = DEFAULT_VARYING_TOL) -> int:
    """How many joints the evaluator's quantizer will find varying in the datasets `cfg`
    makes: a head joint whose postures span more than `tol` rad (a one-cell lattice axis
    without jitter holds still), and the arm joints when the arm moves."""
    r = cfg.robot
    f = float(intrinsics(cfg.camera)[1, 1])
    head = 0
    for (lo, hi), n in zip((r.pan_range, r.tilt_range), r.lattice):
        if r.postures == "lattice":
            width = (hi - lo) / n
            spread = (n - 1) * width + min(r.gaze_jitter_px / f, width)
        else:
            spread = hi - lo
        head += spread > tol
    arm = len(ARM_JOINTS) if r.arm_moves and 2 * r.arm_range > tol else 0
    return head + arm


def camera_record(cfg: GeneratorConfig) -> dict[str, Any]:
    """The manifest's `cameras` record of the datasets `cfg` makes, the part attributes
    read when they are prepared (generate.manifest writes the same values)."""
    cam = cfg.camera
    return {"width": cam.width, "height": cam.height, "K": intrinsics(cam).tolist(), "baseline": cam.baseline,
            "near": cam.near, "far": cam.far, "fov_y_deg": cam.fov_y_deg}
