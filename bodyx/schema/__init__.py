"""The typed boundary every input passes before any work starts: one pydantic schema per
input kind, all in the shared core so that the generator, the evaluator and the sweep
runner read the same file through the same rules.

- `bodyx.schema.manifest`: manifest.json and the generator's resume record;
- `bodyx.schema.config`: the generator config (presets, TOML files, `--set`);
- `bodyx.schema.spec`: a sweep spec.

Strict types throughout: a JSON string is not a number and `true` is not an integer, so
a value written wrong is caught rather than coerced; numbers are finite. A broken input
becomes one line per field, naming it (`cameras.K[0][0]`, `shards[3].path`) and what
was expected (`problems`).
"""
from __future__ import annotations

import json
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class StrictModel(BaseModel):
    """Strict types, finite floats; unknown keys allowed (a newer minor version may add some)."""

    model_config = ConfigDict(strict=True, extra="allow", allow_inf_nan=False)


class ClosedModel(StrictModel):
    """A `StrictModel` that refuses unknown keys: for inputs a person writes (a config,
    a spec), where an unknown key is a typo that would otherwise be ignored."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)


def problems(exc: ValidationError, prefix: str = "") -> list[str]:
    """One line per error of `exc`: `<prefix><field>: expected ..., got <value>`."""
    return [f"{prefix}{field_name(e['loc'])}: {expected(e)}" for e in exc.errors()]


def field_name(loc: tuple) -> str:
    """pydantic's error location as a path: `("shards", 3, "path")` -> `shards[3].path`."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def expected(error: dict[str, Any]) -> str:
    """pydantic's message as "expected ..., got <the JSON value>"."""
    if error["type"] == "missing":
        return "missing"
    if error["type"] == "extra_forbidden":
        return "unknown key"
    if error["type"] in ("value_error", "assertion_error"):   # ours: the message names the value already
        return error["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
    if error["type"] in ("dict_type", "model_type", "model_attributes_type"):
        message = "expected an object"
    elif error["type"] == "finite_number":
        message = "expected a finite number"
    else:
        message = error["msg"].replace("Input should be ", "expected ")
    return f"{message}, got {show(error.get('input'))}"


def show(value: Any) -> str:
    """A value as JSON, shortened to fit an error line."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
