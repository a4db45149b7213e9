"""Typed generation config: dataclasses, named presets, TOML files and `key=value` overrides.

The whole resolved config is dumped into the manifest (as Kubric and LeRobot do), so a
dataset says exactly how it was made. Every field has a documented default; presets only
change fields, never add behaviour.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

from generate.errors import ConfigError


@dataclass
class CameraConfig:
    width: int = 320  # px
    height: int = 240  # px
    fov_y_deg: float = 60.0  # vertical field of view
    baseline: float = 0.08  # m, left-right optical centre distance
    near: float = 0.05  # m
    far: float = 20.0  # m (depth beyond `far` is written as 0 = no return)


@dataclass
class TextureConfig:
    """Robot textures. Sizes are in image pixels at the part's nominal viewing distance
    (the paper's claims C1/C2 depend on texture scale *in the image*, not in metres)."""

    fine_element_px: float = 2.0  # one random dot of the fine texture
    coarse_block_px: float = 64.0  # one uniform block of the coarse texture
    saturation: float = 0.5  # 0 = grey textures, 1 = fully saturated random colours
    resolution: int = 512  # texture image size (px), one tile


@dataclass
class RobotConfig:
    """The paper's test-bed: mobile base, pan/tilt head with two cameras, a 4-DoF arm."""

    head_height: float = 1.05  # m, tilt axis above the floor
    pan_range: tuple[float, float] = (-0.9, 0.9)  # rad
    tilt_range: tuple[float, float] = (-0.35, 0.85)  # rad, positive looks down
    arm_posture: tuple[float, float, float, float] = (1.3, -0.9, 1.1, 0.0)  # rad
    arm_moves: bool = False  # True: the arm joints also take random postures each frame
    arm_range: float = 0.3  # rad, half-width of arm joint motion around arm_posture when it moves
    postures: str = "uniform"  # uniform | lattice: how head postures are drawn (generate/postures.py)
    lattice: tuple[int, int] = (12, 12)  # pan x tilt cells of the `lattice` mode, tiling the ranges
    gaze_jitter_px: float = 0.0  # `lattice`: width (image px) of the random gaze offset box around a cell centre


@dataclass
class WorldConfig:
    static: bool = False  # True: the same base pose, objects and light in every episode
    room_size: tuple[float, float] = (5.0, 4.5)  # m (x, y)
    room_height: float = 2.6  # m
    n_objects: int = 50  # objects scattered in the room
    object_distance: tuple[float, float] = (0.6, 3.0)  # m, from the head, on the floor plane
    object_size: tuple[float, float] = (0.15, 0.9)  # m, largest extent
    base_travel: float = 1.0  # m, how far the base may drive from the room centre
    light_change: bool = True  # random light direction, colour and ambient per episode
    wall_texture_period: float = 0.8  # m, physical size of one wall/floor texture tile


@dataclass
class NoiseConfig:
    sensor_sigma: float = 2.0  # grey levels, Gaussian per pixel and frame
    exposure_sigma: float = 0.12  # log-normal sigma of a per-episode exposure gain


@dataclass
class GeneratorConfig:
    preset: str = "paper"
    seed: int = 0
    episodes: int = 12
    frames_per_episode: int = 300
    frame_period_ns: int = 100_000_000  # 10 Hz
    renderer: str = "auto"  # auto | egl | tiny
    formats: tuple[str, ...] = ("parquet",)
    camera: CameraConfig = field(default_factory=CameraConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)


RENDERERS = ("auto", "egl", "tiny")
POSTURE_MODES = ("uniform", "lattice")

PRESETS: dict[str, dict[str, Any]] = {
    # The seed paper's test-bed with a changing world.
    "paper": {},
    # The same robot in a world that never changes: the method should fail here.
    "static": {"world.static": True},
    # A large room with far walls: the world's disparity hardly changes as the robot
    # drives around, so disparity variance loses its cue (a stress test).
    "large-room": {"world.room_size": (9.0, 7.0), "world.room_height": 3.0, "world.base_travel": 2.0,
                   "world.object_distance": (0.6, 4.5)},
    # The paper scene at half the image size (every px-denominated size unchanged, so the
    # textures look the same in image px): sweeps may render here, once one point agrees
    # with `paper` within its intervals (reports/sweeps/resolution).
    "paper-160": {"camera.width": 160, "camera.height": 120},
    # The arm moves too: posture cells span head and arm joints.
    "moving-arm": {"robot.arm_moves": True},
    # Tiny images and few frames, for tests and smoke runs.
    "tiny": {
        "episodes": 3,
        "frames_per_episode": 40,
        "camera.width": 96,
        "camera.height": 72,
        "texture.coarse_block_px": 24.0,
        "texture.fine_element_px": 1.5,
        "texture.resolution": 256,
        "world.n_objects": 10,
    },
}


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain JSON-able data (tuples become lists)."""
    return dataclasses.asdict(cfg)


def _field_types(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def valid_keys(cls: type = GeneratorConfig, prefix: str = "") -> list[str]:
    keys = []
    for f in dataclasses.fields(cls):
        t = _field_types(cls)[f.name]
        if dataclasses.is_dataclass(t):
            keys += valid_keys(t, f"{prefix}{f.name}.")
        else:
            keys.append(prefix + f.name)
    return keys


def _coerce(key: str, value: Any, typ: Any) -> Any:
    """Convert a TOML value or a `--set` string to the field's type, or say why not."""
    origin = getattr(typ, "__origin__", None)
    if isinstance(value, str) and typ is not str:
        value = _parse_scalar_or_list(value)
    try:
        if typ is bool:
            if isinstance(value, bool):
                return value
            raise TypeError
        if typ is int:
            if isinstance(value, bool) or not float(value).is_integer():
                raise TypeError
            return int(value)
        if typ is float:
            if isinstance(value, bool) or not math.isfinite(float(value)):
                raise TypeError   # inf/nan would reach the manifest as Infinity/NaN: not JSON
            return float(value)
        if typ is str:
            return str(value)
        if origin is tuple:
            args = typ.__args__
            items = list(value) if isinstance(value, (list, tuple)) else [value]
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_coerce(key, v, args[0]) for v in items)
            if len(items) != len(args):
                raise TypeError
            return tuple(_coerce(key, v, a) for v, a in zip(items, args))
    except (TypeError, ValueError):
        pass
    else:
        raise ConfigError(f"config key '{key}': unsupported type {typ}")
    raise ConfigError(f"config key '{key}': expected {_type_name(typ)}, got {value!r}")


def _type_name(typ: Any) -> str:
    if getattr(typ, "__origin__", None) is tuple:
        args = typ.__args__
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {args[0].__name__}"
        return f"a list of {len(args)} numbers"
    return {bool: "true/false", int: "an integer", float: "a finite number", str: "a string"}[typ]


def _parse_scalar_or_list(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if "," in text:
            return [_parse_scalar_or_list(t.strip()) for t in text.split(",")]
        return text


def set_key(cfg: GeneratorConfig, key: str, value: Any) -> None:
    """Set a dotted key (e.g. `world.n_objects`), converting and checking the value."""
    obj: Any = cfg
    parts = key.split(".")
    for name in parts[:-1]:
        if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
            raise _unknown(key)
        obj = getattr(obj, name)
    name = parts[-1]
    if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
        raise _unknown(key)
    typ = _field_types(type(obj))[name]
    if dataclasses.is_dataclass(typ):
        raise ConfigError(f"config key '{key}' is a section; set one of its keys, e.g. '{key}.{dataclasses.fields(typ)[0].name}'")
    setattr(obj, name, _coerce(key, value, typ))


def _unknown(key: str) -> ConfigError:
    return ConfigError(f"unknown config key '{key}'; valid keys: {', '.join(valid_keys())}")


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML/JSON tables as flat dotted keys (`{"world": {"static": true}}` ->
    `{"world.static": True}`), the form `set_key` takes."""
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            flat.update(flatten(v, f"{prefix}{k}."))
        else:
            flat[prefix + k] = v
    return flat


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML config file into flat dotted keys."""
    try:
        with open(path, "rb") as f:
            return flatten(tomllib.load(f))
    except FileNotFoundError:
        raise ConfigError(f"config file '{path}' does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file '{path}' is a directory; expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"config file '{path}' cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file '{path}': not UTF-8 text; expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file '{path}': not valid TOML ({exc})") from None
    except ValueError as exc:   # a path no file can have, e.g. with a NUL byte
        raise ConfigError(f"config file {str(path)!r}: not a usable path ({exc})") from None


def build_config(
    preset: str = "paper",
    file_values: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
) -> GeneratorConfig:
    """Preset, then config-file values, then command-line overrides; then validate."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset '{preset}'; valid presets: {', '.join(PRESETS)}")
    cfg = GeneratorConfig(preset=preset)
    for source in (PRESETS[preset], file_values or {}, overrides or {}):
        for key, value in source.items():
            set_key(cfg, key, value)
    validate(cfg)
    return cfg


def validate(cfg: GeneratorConfig) -> None:
    """Reject values that cannot make a sensible dataset, naming the key and the valid range."""
    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise ConfigError(f"config key '{key}': expected {what}, got {_get(cfg, key)!r}")

    c = cfg.camera
    need(16 <= c.width <= 4096, "camera.width", "an integer in 16..4096")
    need(16 <= c.height <= 4096, "camera.height", "an integer in 16..4096")
    need(5 <= c.fov_y_deg <= 150, "camera.fov_y_deg", "degrees in 5..150")
    need(0.005 <= c.baseline <= 1.0, "camera.baseline", "metres in 0.005..1.0")
    need(0 < c.near < c.far <= 65.0, "camera.far", "0 < near < far <= 65 m (16-bit mm depth)")
    need(cfg.episodes >= 1 and cfg.episodes <= 100_000, "episodes", "an integer in 1..100000")
    need(1 <= cfg.frames_per_episode <= 1_000_000, "frames_per_episode", "an integer in 1..1000000")
    need(cfg.seed >= 0, "seed", "a non-negative integer")
    need(cfg.frame_period_ns > 0, "frame_period_ns", "a positive integer")
    need(cfg.renderer in RENDERERS, "renderer", "one of " + ", ".join(RENDERERS))
    # imported here: the writers bring pyarrow and MCAP's protobuf, which a config alone does not need
    from generate.writers import writers

    formats = writers()
    need(len(cfg.formats) > 0 and all(f in formats for f in cfg.formats), "formats",
         "a list of " + ", ".join(formats))
    need(len(set(cfg.formats)) == len(cfg.formats), "formats", "each format at most once")
    t = cfg.texture
    need(0.5 <= t.fine_element_px <= 64, "texture.fine_element_px", "pixels in 0.5..64")
    need(2 <= t.coarse_block_px <= 2048, "texture.coarse_block_px", "pixels in 2..2048")
    need(0 <= t.saturation <= 1, "texture.saturation", "a number in 0..1")
    need(32 <= t.resolution <= 4096, "texture.resolution", "an integer in 32..4096")
    r = cfg.robot
    need(-3.1 <= r.pan_range[0] < r.pan_range[1] <= 3.1, "robot.pan_range", "[lo, hi] with -3.1 <= lo < hi <= 3.1")
    need(-1.5 <= r.tilt_range[0] < r.tilt_range[1] <= 1.5, "robot.tilt_range", "[lo, hi] with -1.5 <= lo < hi <= 1.5")
    need(0.3 <= r.head_height <= 3.0, "robot.head_height", "metres in 0.3..3")
    need(0 <= r.arm_range <= 1.5, "robot.arm_range", "radians in 0..1.5")
    need(r.postures in POSTURE_MODES, "robot.postures", "one of " + ", ".join(POSTURE_MODES))
    need(all(1 <= n <= 1000 for n in r.lattice), "robot.lattice", "[pan cells, tilt cells], each in 1..1000")
    need(0 <= r.gaze_jitter_px <= 10_000, "robot.gaze_jitter_px", "pixels in 0..10000")
    need(r.postures == "lattice" or r.gaze_jitter_px == 0, "robot.gaze_jitter_px",
         "0 unless robot.postures = \"lattice\" (uniform postures have no set jitter)")
    w = cfg.world
    need(0 <= w.n_objects <= 500, "world.n_objects", "an integer in 0..500")
    need(0 < w.object_distance[0] < w.object_distance[1], "world.object_distance", "[near, far] with 0 < near < far")
    need(0 < w.object_size[0] <= w.object_size[1], "world.object_size", "[min, max] with 0 < min <= max")
    need(min(w.room_size) >= 3.0, "world.room_size", "both sides >= 3 m")
    need(w.base_travel >= 0 and w.base_travel < min(w.room_size) / 2 - 1.0, "world.base_travel",
         "metres >= 0 that keep the robot 1 m from the walls")
    need(w.wall_texture_period > 0, "world.wall_texture_period", "a positive length (m)")
    need(cfg.noise.sensor_sigma >= 0, "noise.sensor_sigma", "a non-negative number")
    need(cfg.noise.exposure_sigma >= 0, "noise.exposure_sigma", "a non-negative number")


def _get(cfg: Any, key: str) -> Any:
    for name in key.split("."):
        cfg = getattr(cfg, name)
    return cfg
