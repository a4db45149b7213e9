"""The generator config as one typed schema: every key, its type, its default and its
valid range, with the rules that tie keys together (near < far, lo < hi, gaze jitter only
with the lattice, the base kept 1 m from the walls, the last timestamp within int64).

`generate.config` assembles a config from a preset, a TOML file and command-line values
and validates it here, once; a bad value becomes one line naming the dotted key and what
was expected (`config_problem`). Values are strict (a TOML string is not a number and
`true` is not an integer; an integer is accepted where a number is expected, and lists
where a tuple is), so nothing is coerced behind the user's back.

The field order and defaults are the dataset's identity: `to_dict` of a config is
hashed into the manifest's `config_sha256` and the sweep store's address, so a field is
never renamed, reordered or given a new default without meaning to give every dataset a
new identity (tests/test_config_schema.py holds the bytes).

This module imports nothing from `generate`: the shard formats a config may name come
from the generator's writer registry through the validation context (`"formats"`).
"""
from __future__ import annotations

import typing
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator
from pydantic.fields import FieldInfo

from bodyx.cli import SEED_MAX
from bodyx.contract import DEFAULT_IMAGE_CODEC, IMAGE_CODECS
from bodyx.schema import ClosedModel, FiniteFloat

INT64_MAX = 2**63 - 1   # Parquet's t_ns column and MCAP's log time are 64-bit nanoseconds
RENDERERS = ("auto", "egl", "tiny")
POSTURE_MODES = ("uniform", "lattice")
DEPTH_FAR_MAX = 65.0    # m: depth is written as 16-bit millimetres

#: A tuple field takes a TOML/JSON list (lax only about the container; items stay strict).
Pair = Annotated[tuple[FiniteFloat, FiniteFloat], Field(strict=False)]


def _f(default: Any, what: str, **constraints: Any) -> Any:
    """A field whose range, in words, is `what`: the message when a constraint fails."""
    return Field(default, description=what, **constraints)


def _bad(key: str, what: str, value: Any) -> ValueError:
    """A cross-field rule's failure, worded like a field's: the key, the range, the value."""
    return ValueError(f"config key '{key}': expected {what}, got {value!r}")


class _Section(ClosedModel):
    """A config section: closed (an unknown key is a typo), frozen (a config is a value:
    the dataset it makes is addressed by its hash, so it must not change after checking)."""

    model_config = ConfigDict(frozen=True)


class CameraConfig(_Section):
    width: int = _f(320, "an integer in 16..4096", ge=16, le=4096)  # px
    height: int = _f(240, "an integer in 16..4096", ge=16, le=4096)  # px
    fov_y_deg: FiniteFloat = _f(60.0, "degrees in 5..150", ge=5, le=150)  # vertical field of view
    baseline: FiniteFloat = _f(0.08, "metres in 0.005..1.0", ge=0.005, le=1.0)  # left-right optical centre distance
    near: FiniteFloat = _f(0.05, "0 < near < far <= 65 m (16-bit mm depth)", gt=0)  # m
    # m (depth beyond `far` is written as 0 = no return)
    far: FiniteFloat = _f(20.0, "0 < near < far <= 65 m (16-bit mm depth)", gt=0, le=DEPTH_FAR_MAX)

    @model_validator(mode="after")
    def _near_before_far(self) -> CameraConfig:
        if not self.near < self.far:
            raise _bad("camera.far", "0 < near < far <= 65 m (16-bit mm depth)", self.far)
        return self


class TextureConfig(_Section):
    """Robot textures. Sizes are in image pixels at the part's nominal viewing distance
    (the paper's claims C1/C2 depend on texture scale *in the image*, not in metres)."""

    fine_element_px: FiniteFloat = _f(2.0, "pixels in 0.5..64", ge=0.5, le=64)  # one random dot of the fine texture
    coarse_block_px: FiniteFloat = _f(64.0, "pixels in 2..2048", ge=2, le=2048)  # one uniform block of the coarse texture
    saturation: FiniteFloat = _f(0.5, "a number in 0..1", ge=0, le=1)  # 0 = grey, 1 = fully saturated random colours
    resolution: int = _f(512, "an integer in 32..4096", ge=32, le=4096)  # texture image size (px), one tile


def _range_rule(key: str, bound: float) -> Any:
    """A `[lo, hi]` joint range inside ±bound with lo < hi, as a field validator."""
    def check(value: tuple[float, float]) -> tuple[float, float]:
        if not -bound <= value[0] < value[1] <= bound:
            raise _bad(key, f"[lo, hi] with -{bound} <= lo < hi <= {bound}", list(value))
        return value
    return check


class RobotConfig(_Section):
    """The paper's test-bed: mobile base, pan/tilt head with two cameras, a 4-DoF arm."""

    head_height: FiniteFloat = _f(1.05, "metres in 0.3..3", ge=0.3, le=3.0)  # m, tilt axis above the floor
    pan_range: Pair = _f((-0.9, 0.9), "[lo, hi] with -3.1 <= lo < hi <= 3.1")  # rad
    tilt_range: Pair = _f((-0.35, 0.85), "[lo, hi] with -1.5 <= lo < hi <= 1.5")  # rad, positive looks down
    arm_posture: Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat], Field(strict=False)] = _f(
        (1.3, -0.9, 1.1, 0.0), "[shoulder yaw, shoulder pitch, elbow, wrist] in rad")
    arm_moves: bool = _f(False, "true/false")  # True: the arm joints also take random postures each frame
    # rad, half-width of arm joint motion around arm_posture when it moves
    arm_range: FiniteFloat = _f(0.3, "radians in 0..1.5", ge=0, le=1.5)
    # uniform | lattice: how head postures are drawn (generate/postures.py)
    postures: Literal["uniform", "lattice"] = _f("uniform", "one of " + ", ".join(POSTURE_MODES))
    # pan x tilt cells of the `lattice` mode, tiling the ranges
    lattice: Annotated[tuple[Annotated[int, Field(ge=1, le=1000)], Annotated[int, Field(ge=1, le=1000)]],
                       Field(strict=False)] = _f((12, 12), "[pan cells, tilt cells], each in 1..1000")
    # `lattice`: width (image px) of the random gaze offset box around a cell centre
    gaze_jitter_px: FiniteFloat = _f(0.0, "pixels in 0..10000", ge=0, le=10_000)

    _pan = field_validator("pan_range")(_range_rule("robot.pan_range", 3.1))
    _tilt = field_validator("tilt_range")(_range_rule("robot.tilt_range", 1.5))

    @model_validator(mode="after")
    def _jitter_needs_lattice(self) -> RobotConfig:
        if self.gaze_jitter_px != 0 and self.postures != "lattice":
            raise _bad("robot.gaze_jitter_px", "0 unless robot.postures = \"lattice\" (uniform postures have "
                       "no set jitter)", self.gaze_jitter_px)
        return self


class WorldConfig(_Section):
    static: bool = _f(False, "true/false")  # True: the same base pose, objects and light in every episode
    room_size: Pair = _f((5.0, 4.5), "both sides in 3..1000 m")  # m (x, y)
    room_height: FiniteFloat = _f(2.6, "metres in (0, 1000]", gt=0, le=1000)  # m
    n_objects: int = _f(50, "an integer in 0..500", ge=0, le=500)  # objects scattered in the room
    object_distance: Pair = _f((0.6, 3.0), "[near, far] with 0 < near < far <= 1000 m")  # m, from the head, on the floor plane
    object_size: Pair = _f((0.15, 0.9), "[min, max] with 0 < min <= max <= 1000 m")  # m, largest extent
    base_travel: FiniteFloat = _f(1.0, "metres >= 0 that keep the robot 1 m from the walls",
                                  ge=0)  # m, how far the base may drive from the room centre
    light_change: bool = _f(True, "true/false")  # random light direction, colour and ambient per episode
    # m, physical size of one wall/floor texture tile
    wall_texture_period: FiniteFloat = _f(0.8, "metres in (0, 1000]", gt=0, le=1000)

    @field_validator("room_size")
    @classmethod
    def _room(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not 3.0 <= min(value) <= max(value) <= 1000.0:
            raise _bad("world.room_size", "both sides in 3..1000 m", list(value))
        return value

    @field_validator("object_distance")
    @classmethod
    def _distance(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not 0 < value[0] < value[1] <= 1000:
            raise _bad("world.object_distance", "[near, far] with 0 < near < far <= 1000 m", list(value))
        return value

    @field_validator("object_size")
    @classmethod
    def _size(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not 0 < value[0] <= value[1] <= 1000:
            raise _bad("world.object_size", "[min, max] with 0 < min <= max <= 1000 m", list(value))
        return value

    @model_validator(mode="after")
    def _base_inside_room(self) -> WorldConfig:
        if not self.base_travel < min(self.room_size) / 2 - 1.0:
            raise _bad("world.base_travel", f"metres >= 0 that keep the robot 1 m from the walls (below "
                       f"{min(self.room_size) / 2 - 1.0:g} in a {self.room_size[0]:g} x {self.room_size[1]:g} m room)",
                       self.base_travel)
        return self


class NoiseConfig(_Section):
    sensor_sigma: FiniteFloat = _f(2.0, "grey levels in 0..1000", ge=0, le=1000)  # grey levels, Gaussian per pixel and frame
    exposure_sigma: FiniteFloat = _f(0.12, "a log-normal sigma in 0..10", ge=0, le=10)  # log-normal sigma of a per-episode exposure gain


class GeneratorConfig(_Section):
    preset: str = _f("paper", "a preset name")
    seed: int = _f(0, f"a seed in 0..{SEED_MAX}", ge=0, le=SEED_MAX)
    episodes: int = _f(12, "an integer in 1..100000", ge=1, le=100_000)
    frames_per_episode: int = _f(300, "an integer in 1..1000000", ge=1, le=1_000_000)
    frame_period_ns: int = _f(100_000_000, "a positive integer", gt=0)  # 10 Hz
    renderer: Literal["auto", "egl", "tiny"] = _f("auto", "one of " + ", ".join(RENDERERS))
    formats: Annotated[tuple[str, ...], Field(strict=False)] = _f(("parquet",), "a list of shard format names")
    camera: CameraConfig = Field(default_factory=CameraConfig)
    texture: TextureConfig = Field(default_factory=TextureConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    world: WorldConfig = Field(default_factory=WorldConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    # How Parquet image cells are encoded (bodyx.contract.IMAGE_CODECS). A config field, so
    # that it is part of the dataset's identity (`config_sha256`: `--resume` with another
    # codec is refused as another config), but the last one and left out of `to_dict` at
    # its default (`generate.config.to_dict`), so a PNG config keeps its bytes and identity.
    image_codec: Literal[IMAGE_CODECS] = _f(DEFAULT_IMAGE_CODEC, "one of " + ", ".join(IMAGE_CODECS))

    @field_validator("formats", mode="before")
    @classmethod
    def _one_format(cls, value: Any) -> Any:
        """`formats = "mcap"` means the one format, as `--format mcap` does."""
        return (value,) if isinstance(value, str) else value

    @field_validator("formats")
    @classmethod
    def _known_formats(cls, value: tuple[str, ...], info: ValidationInfo) -> tuple[str, ...]:
        known = (info.context or {}).get("formats")
        if known is not None and not (value and all(f in known for f in value)):
            raise _bad("formats", "a list of " + ", ".join(known), list(value))
        if len(set(value)) != len(value):
            raise _bad("formats", "each format at most once", list(value))
        return value

    @model_validator(mode="after")
    def _codec_fits_formats(self) -> GeneratorConfig:
        # MCAP shards are for Foxglove and rerun, which read neither raw-zstd cells nor
        # their NPY payload as images; the writer passes PNG colour images through.
        if self.image_codec != DEFAULT_IMAGE_CODEC and "mcap" in self.formats:
            raise _bad("image_codec", f"{DEFAULT_IMAGE_CODEC} with the mcap format (MCAP shards carry PNG images "
                       "for Foxglove and rerun)", self.image_codec)
        return self

    @model_validator(mode="after")
    def _last_timestamp_fits(self) -> GeneratorConfig:
        # A frame's t_ns is frame index x frame_period_ns (generate/episode.py); the bound is
        # taken over the whole run, so a timeline that numbers frames across episodes fits too.
        if self.frame_period_ns * self.episodes * self.frames_per_episode > INT64_MAX:
            raise _bad("frame_period_ns", f"a period whose run, frame_period_ns x episodes x frames_per_episode "
                       f"({self.episodes} x {self.frames_per_episode}), stays within int64 nanoseconds "
                       f"(<= {INT64_MAX // (self.episodes * self.frames_per_episode)})", self.frame_period_ns)
        return self


# ------------------------------------------------------------------ keys and types
def section_models() -> dict[str, type[_Section]]:
    """The sections of the config, by name."""
    return {name: f.annotation for name, f in GeneratorConfig.model_fields.items()
            if isinstance(f.annotation, type) and issubclass(f.annotation, _Section)}


def leaf(key: str) -> FieldInfo | None:
    """The field a dotted key names (`world.n_objects`), or None if it names no value."""
    parts = key.split(".")
    sections = section_models()
    if len(parts) == 1:
        return None if key in sections else GeneratorConfig.model_fields.get(key)
    if len(parts) == 2 and parts[0] in sections:
        return sections[parts[0]].model_fields.get(parts[1])
    return None


def valid_keys() -> list[str]:
    """Every dotted key, in field order."""
    keys = []
    sections = section_models()
    for name in GeneratorConfig.model_fields:
        keys += [f"{name}.{k}" for k in sections[name].model_fields] if name in sections else [name]
    return keys


def type_name(info: FieldInfo) -> str:
    """What a field's type is, in words, for a value of the wrong type."""
    typ = info.annotation
    if typing.get_origin(typ) is tuple:
        args = typing.get_args(typ)
        if len(args) == 2 and args[1] is Ellipsis:
            return "a list of strings"
        items = {typing.get_origin(a) is Annotated and typing.get_args(a)[0] or a for a in args}
        return f"a list of {len(args)} {'integers' if items == {int} else 'numbers'}"
    if typing.get_origin(typ) is Literal:
        return "one of " + ", ".join(typing.get_args(typ))
    return {bool: "true/false", int: "an integer", float: "a finite number", str: "a string"}[typ]


def is_text(info: FieldInfo) -> bool:
    """Whether a field holds text (a `--set` value for it is taken as written, not parsed)."""
    return info.annotation is str or typing.get_origin(info.annotation) is Literal


#: pydantic error types that mean "the wrong kind of value" rather than "out of range".
TYPE_ERRORS = {"int_type", "int_parsing", "int_from_float", "float_type", "float_parsing", "finite_number",
               "bool_type", "bool_parsing", "string_type", "tuple_type", "list_type", "too_short",
               "too_long", "iterable_type", "missing"}   # missing: a tuple item short


def config_problem(exc: ValidationError, flat: dict[str, Any]) -> str:
    """The first error of a config's validation as one line naming the dotted key, what
    was expected and the value given (`flat`: the dotted keys as given, for the value);
    further errors are counted, since the first fix often changes the rest."""
    lines = []
    for e in exc.errors():
        if e["type"] == "value_error":   # ours (`_bad`): the message names key, range and value
            lines.append(e["msg"].removeprefix("Value error, "))
            continue
        key = ".".join(str(p) for p in e["loc"] if not isinstance(p, int))
        info = leaf(key)
        if info is None:   # not a field: a rule of the whole config (none exists that names no key)
            lines.append(f"config: {e['msg']}")
            continue
        value = flat.get(key, e.get("input"))
        what = type_name(info) if e["type"] in TYPE_ERRORS else info.description
        lines.append(f"config key '{key}': expected {what}, got {value!r}")
    more = f" (and {len(lines) - 1} more problem{'s' if len(lines) > 2 else ''})" if len(lines) > 1 else ""
    return lines[0] + more
