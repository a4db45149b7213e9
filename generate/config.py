"""The generation config: named presets, TOML files and `key=value` overrides, resolved
into one typed, checked `GeneratorConfig` (the schema: `bodyx/schema/config.py`).

The whole resolved config is dumped into the manifest (as Kubric and LeRobot do), so a
dataset says exactly how it was made. Every field has a documented default; presets only
change fields, never add behaviour. Values are applied in one order, later winning:
preset < `--config` file < command-line flags < `--set` (the CLI passes flags as
`overrides` and `--set` as `set_values`).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from bodyx.contract import DEFAULT_IMAGE_CODEC
from bodyx.schema.config import (POSTURE_MODES, RENDERERS, CameraConfig, GeneratorConfig, NoiseConfig,
                                 RobotConfig, TextureConfig, WorldConfig, config_problem, is_text, leaf,
                                 section_models, type_name)
from bodyx.schema.config import valid_keys as _schema_keys
from generate.errors import ConfigError

__all__ = ["PRESETS", "RENDERERS", "POSTURE_MODES", "ConfigError", "GeneratorConfig", "CameraConfig",
           "TextureConfig", "RobotConfig", "WorldConfig", "NoiseConfig", "build_config", "load_toml", "flatten",
           "valid_keys", "to_dict", "parse_set_value"]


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


def to_dict(cfg: GeneratorConfig) -> dict[str, Any]:
    """The config as plain JSON-able data (tuples become lists), in field order: hashed
    sorted into `config_sha256` and the sweep store's address, written as is into the
    manifest. `image_codec` is left out at its default (PNG): it is the one field added
    after datasets and sweep stores were addressed by these bytes, and a PNG config must
    keep its identity (tests/data/config_dicts.json); any other codec is in, so its
    datasets are another identity."""
    data = cfg.model_dump(mode="json")
    if data["image_codec"] == DEFAULT_IMAGE_CODEC:
        del data["image_codec"]
    return data


def valid_keys() -> list[str]:
    """Every dotted key a preset, a TOML file or `--set` may set, in field order
    (`preset` is not one: it is chosen with `--preset`, and the label must name the
    preset that was applied)."""
    return [k for k in _schema_keys() if k != "preset"]


def check_key(key: str) -> None:
    """Refuse a dotted key that names no settable value, saying what it is instead."""
    if key == "preset":
        raise ConfigError("config key 'preset' cannot be set: it only labels the preset that was applied; "
                          "use --preset NAME")
    if leaf(key) is not None:
        return
    sections = section_models()
    if key in sections:
        first = next(iter(sections[key].model_fields))
        raise ConfigError(f"config key '{key}' is a section; set one of its keys, e.g. '{key}.{first}'")
    parts = key.split(".")
    for i in range(1, len(parts)):
        head = ".".join(parts[:i])
        if leaf(head) is not None:
            raise ConfigError(f"config key '{head}' holds a value, not a table (got '{key}')")
    close = difflib.get_close_matches(key, valid_keys(), n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    raise ConfigError(f"unknown config key '{key}'; {hint}valid keys: {', '.join(valid_keys())}")


def parse_set_value(key: str, text: str) -> Any:
    """A `--set KEY=VALUE` value as the TOML value it spells (`40`, `true`, `[6, 4]`,
    `"x"`), or comma-separated items (`parquet,mcap`, `-0.5,0.5`); taken as written for a
    text key (`renderer=egl`) and when it spells no TOML value, so that the schema names
    the key and the type it expected. An integral number for an integer key is that
    integer (`frame_period_ns=5e7`), as a command line spells large counts."""
    info = leaf(key)
    if info is None:
        check_key(key)
    if is_text(info):
        return text
    value = _toml_value(text)
    if info.annotation is int and isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def _toml_value(text: str) -> Any:
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        parsed = None
    if parsed is not None and set(parsed) == {"v"}:   # one value: `1\nseed = 5` is not one
        return parsed["v"]
    if "," in text:
        return [_toml_value(t.strip()) for t in text.split(",")]
    return text


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML/JSON tables as flat dotted keys (`{"world": {"static": true}}` ->
    `{"world.static": True}`), the form `build_config` takes."""
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            flat.update(flatten(v, f"{prefix}{k}."))
        else:
            flat[prefix + k] = v
    return flat


def _check_tables(data: dict[str, Any], path: str, prefix: str = "") -> None:
    """Every table of a config file must be a section: a table where a value belongs
    (`[camera.width]`, even an empty one, which flattening would drop) is refused."""
    for k, v in data.items():
        if isinstance(v, dict):
            key = prefix + k
            if prefix == "" and key in section_models():
                _check_tables(v, path, key + ".")
                continue
            info = leaf(key)
            if info is None:
                _check_key_in(path, key)
            raise ConfigError(f"config file '{path}': config key '{key}': expected {type_name(info)}, got a table")


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML config file into flat dotted keys."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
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
    _check_tables(data, str(path))
    flat = flatten(data)
    for key in flat:
        _check_key_in(str(path), key)
    return flat


def _check_key_in(path: str, key: str) -> None:
    """`check_key`, its error naming the config file the key came from."""
    try:
        check_key(key)
    except ConfigError as exc:
        raise ConfigError(f"config file '{path}': {exc}") from None


def build_config(
    preset: str = "paper",
    file_values: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
    set_values: dict[str, str] | None = None,
) -> GeneratorConfig:
    """The preset, then config-file values, then typed overrides (the CLI's flags, a
    sweep's point), then `--set` strings (parsed as TOML values): later wins. Then one
    validation of the whole config; the first problem is the ConfigError's one line."""
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    flat: dict[str, Any] = {}
    for source in (PRESETS[preset], file_values or {}, overrides or {}):
        for key, value in source.items():
            check_key(key)
            flat[key] = value
    for key, text in (set_values or {}).items():
        check_key(key)
        flat[key] = parse_set_value(key, text)
    nested: dict[str, Any] = {"preset": preset}
    for key, value in flat.items():
        section, _, name = key.rpartition(".")
        (nested.setdefault(section, {}) if section else nested)[name] = value
    # imported here: the writers bring pyarrow and MCAP's protobuf, which a config alone does not need
    from generate.writers import writers

    try:
        return GeneratorConfig.model_validate(nested, context={"formats": list(writers())})
    except ValidationError as exc:
        raise ConfigError(config_problem(exc, flat)) from None
