"""The choices that decide a table's content, as one frozen, validated value.

A table (bodyx_eval.cells, bodyx_eval.dense.table) is a function of the data and of
these settings alone; what else a builder is given (a progress bar, a frame counter, the
key to record) is run-time plumbing. So the settings are what a table's cache key hashes
(`cell_table_key`) and what a report records about how its tables were built, both as
`dataclasses.asdict`: a new field enters the key and the record without anyone having
to remember it.

Two kinds, on a common base (`TableSettings`, the choices every table shares): the
centre table's (`CellTableSettings`: the centre region and the mean patch) and the dense
table's (`DenseTableSettings`: the patch grid). Separate kinds rather than one class with
fields a builder ignores: a field that is hashed but never read would split the cache
for nothing, and a user setting it would be told nothing. Every value is checked when the
settings are made, so a bad one is one `BodyxError` line naming the field, before any
frame is read.
"""
from __future__ import annotations

import math
import numbers
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from bodyx_eval.attributes import ATTRIBUTES, Attribute, get_attribute
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import CELL_THRESHOLD, VISIT_THRESHOLD
from bodyx_eval.quantizer import get_quantizer
from bodyx_eval.variance import DEFAULT_FLOOR_RATIO

DEFAULT_MIN_VISITS = 5
DEFAULT_CENTRE = 8   # the paper's centre region (px)


@dataclass(frozen=True)
class TableSettings:
    """What every table shares. `attributes`: registry names, in column order;
    `attribute_params`: constructor parameters per attribute (a subset of `attributes`);
    `quantizer`: a name or a spec (bodyx_eval.quantizer); cells with fewer than
    `min_visits` visits are dropped; `floor_ratio`: the log floor of the normalization
    (bodyx_eval.variance.normalize); `visit_threshold`, `cell_threshold`: the truth's
    shares (bodyx_eval.groundtruth); `episodes`: only these episodes (None = all);
    `max_frames`: only the first N frames. Lists given become tuples, so equal choices
    make equal settings."""

    attributes: tuple[str, ...]
    attribute_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    quantizer: str | dict[str, Any] = "grid"
    min_visits: int = DEFAULT_MIN_VISITS
    floor_ratio: float = DEFAULT_FLOOR_RATIO
    visit_threshold: float = VISIT_THRESHOLD
    cell_threshold: float = CELL_THRESHOLD
    episodes: tuple[int, ...] | None = None
    max_frames: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.attributes, (list, tuple)):
            raise BodyxError(f"attributes: expected a list of attribute names, got {self.attributes!r}")
        self._set("attributes", tuple(self.attributes))
        _check_attributes(self.attributes)
        _check_params(self.attributes, self.attribute_params)
        self._set("attribute_params", {name: dict(values) for name, values in self.attribute_params.items()})
        if not isinstance(self.quantizer, (str, dict)):
            raise BodyxError(f"quantizer: expected a name or an object of parameters, got {self.quantizer!r}")
        get_quantizer(self.quantizer)   # a bad spec is one line naming the quantizer and its field
        self._integer("min_visits", 1)
        self._integer("max_frames", 1, optional=True)
        if not (_is_real(self.floor_ratio) and 0 < self.floor_ratio < float("inf")):
            raise BodyxError(f"floor_ratio: expected a positive number, got {self.floor_ratio!r}")
        for name in ("visit_threshold", "cell_threshold"):
            value = getattr(self, name)
            if not (_is_real(value) and 0 <= value < 1):
                raise BodyxError(f"{name}: expected a share in [0, 1), got {value!r}")
        if self.episodes is not None:
            episodes = tuple(self.episodes) if isinstance(self.episodes, (list, tuple)) else ()
            if not episodes or not all(_is_int(e) and e >= 0 for e in episodes) or len(set(episodes)) < len(episodes):
                raise BodyxError(f"episodes: expected distinct episode indices >= 0, got {self.episodes!r}")
            self._set("episodes", tuple(int(e) for e in episodes))

    def make_attributes(self) -> list[Attribute]:
        """A fresh instance of every attribute, with its parameters (not yet prepared)."""
        return [get_attribute(name, **self.attribute_params.get(name, {})) for name in self.attributes]

    def _integer(self, name: str, least: int, optional: bool = False) -> None:
        value = getattr(self, name)
        if value is None and optional:
            return
        if not _is_int(value) or value < least:
            raise BodyxError(f"{name}: expected an integer >= {least}{' or none' if optional else ''}, got {value!r}")
        self._set(name, int(value))

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)


@dataclass(frozen=True)
class CellTableSettings(TableSettings):
    """The centre table's: `centre`, the side of the centre region the attributes and the
    truth use (px, even, so it sits on the principal point; 2..64); `mean_patch`, the side
    of the mean patch kept per cell for the mosaic (px)."""

    centre: int = DEFAULT_CENTRE
    mean_patch: int = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (_is_int(self.centre) and 2 <= self.centre <= 64 and self.centre % 2 == 0):
            raise BodyxError(f"centre: expected an even number of pixels in 2..64, got {self.centre!r}")
        self._set("centre", int(self.centre))
        self._integer("mean_patch", 1)


@dataclass(frozen=True)
class DenseTableSettings(TableSettings):
    """The dense table's: patches of side `patch` every `stride` px (PatchGrid); the
    attributes are prepared for a region of side `patch`, and the mean patch is the patch."""

    patch: int = 8
    stride: int = 8

    def __post_init__(self) -> None:
        super().__post_init__()
        self._integer("patch", 1)
        self._integer("stride", 1)


def first_episodes(count: int | None) -> tuple[int, ...] | None:
    """`episodes` for "the first `count` episodes" (the CLI's --episodes K, a sweep's axis)."""
    if count is None:
        return None
    if not _is_int(count) or count < 1:
        raise BodyxError(f"episodes: expected the number of first episodes to use (>= 1), got {count!r}")
    return tuple(range(int(count)))


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_attributes(attributes: tuple[str, ...]) -> None:
    if not attributes:
        raise BodyxError("attributes: at least one attribute is needed")
    unknown = [str(a) for a in attributes if a not in ATTRIBUTES]
    if unknown:
        raise BodyxError(f"attributes: unknown attribute(s) {', '.join(unknown)}; "
                         f"valid: {', '.join(sorted(ATTRIBUTES))}")
    repeated = sorted({a for a in attributes if attributes.count(a) > 1})
    if repeated:
        raise BodyxError(f"attributes: attribute(s) given twice: {', '.join(repeated)}")


def _check_params(attributes: tuple[str, ...], params: Any) -> None:
    """Every entry names a requested attribute and holds parameters its constructor takes,
    each of the annotated type, with a value it accepts."""
    if not isinstance(params, dict):
        raise BodyxError(f"attribute_params: expected an object of attribute -> parameters, got {params!r}")
    for name, values in params.items():
        if name not in ATTRIBUTES:
            raise BodyxError(f"attribute_params: unknown attribute '{name}'; valid: {', '.join(sorted(ATTRIBUTES))}")
        if name not in attributes:
            raise BodyxError(f"attribute_params: given for '{name}', which is not requested "
                             f"(attributes: {', '.join(attributes)})")
        if not isinstance(values, dict):
            raise BodyxError(f"attribute_params: {name}: expected an object of parameters, got {values!r}")
        hints = typing.get_type_hints(ATTRIBUTES[name].__init__)
        for key, value in values.items():
            if key in hints and not _has_type(value, hints[key]):
                raise BodyxError(f"attribute_params: {name}: {key}: expected {_type_name(hints[key])}, got {value!r}")
        try:
            get_attribute(name, **values)
        except BodyxError as exc:
            raise BodyxError(f"attribute_params: {exc}") from None


def _members(hint: Any) -> tuple[Any, ...]:
    return typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)


def _has_type(value: Any, hint: Any) -> bool:
    """Whether a parameter value (from JSON: bool, int, float, str, None, list, dict) fits
    an annotation; an int fits a float (JSON writes 2.0 as 2), a bool never fits a number,
    and NaN or infinity (JSON's NaN, Infinity) no float parameter."""
    for member in _members(hint):
        if member is float and _is_real(value) and math.isfinite(value):
            return True
        if member is int and _is_int(value):
            return True
        if member in (type(None), bool, str) and type(value) is member:
            return True
        if member not in (float, int, type(None), bool, str):
            return True   # a richer annotation: the constructor judges the value
    return False


def _type_name(hint: Any) -> str:
    return " or ".join("null" if m is type(None) else getattr(m, "__name__", str(m)) for m in _members(hint))
