"""One registry for every kind of bodyx plugin: attributes, classifiers, quantizers,
shard writers (and dataset readers).

A built-in plugin registers itself when its module is imported (`@REGISTRY.register`);
an out-of-tree one is an installed distribution's entry point in the kind's group
(`GROUPS`), loaded on the first lookup or listing, once, so that importing bodyx stays
as cheap as before and an installed plugin needs no import in any script. An entry
point that cannot be loaded is one line in the caller's error class, naming the entry
point and its distribution, never a traceback: a broken install is the user's input.

Stdlib only: both `generate` and `bodyx_eval` import it.
"""
from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Collection, Iterable, Iterator, Sequence
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")
U = TypeVar("U")

# kind -> entry-point group an installed distribution declares its plugins under
GROUPS = {
    "attribute": "bodyx.attributes",
    "classifier": "bodyx.classifiers",
    "quantizer": "bodyx.quantizers",
    "writer": "bodyx.writers",
    "reader": "bodyx.readers",
}


class Registry(Generic[T]):
    """Plugins of one kind by name, in table order.

    A plugin is named by its attribute `key` ("name"; writers use "format"), and a
    second, different plugin under a taken name is refused: a plugin never silently
    replaces a built-in. Table order (`names`, iteration) is declared by the plugins, not
    numbered: a registry with `roles` sorts by each plugin's `role` attribute in that
    order, and within a role (or without roles) by registration order, i.e. built-ins
    in the alphabetical order their package imports them (`import_submodules`) and then
    entry points. A role says what a plugin is for (the method, a baseline, a bound), so
    a new one lands in the right part of every table without knowing the others, which
    position numbers spread over files could not do.
    """

    def __init__(self, kind: str, error: type[Exception], *, key: str = "name", roles: Sequence[str] = (),
                 group: str | None = None) -> None:
        self.kind = kind
        self.group = group or GROUPS[kind]
        self.roles = tuple(roles)
        self._error = error
        self._key = key
        self._plugins: dict[str, T] = {}
        self._loaded = False

    def register(self, plugin: T) -> T:
        """Add `plugin` under its name (usable as a class decorator); registering the same
        object again is a no-op, so an entry point may name a self-registering class."""
        name = getattr(plugin, self._key)
        role = getattr(plugin, "role", None)
        if self.roles and role not in self.roles:
            raise self._error(f"{self.kind} {name!r}: role {role!r} is not one of {', '.join(self.roles)}")
        if self._plugins.get(name, plugin) is not plugin:
            raise self._error(f"two {self.kind}s are named {name!r}; a plugin must not reuse a taken name")
        self._plugins[name] = plugin
        return plugin

    def names(self) -> list[str]:
        """Every name, in table order."""
        self._load()
        if not self.roles:
            return list(self._plugins)
        return sorted(self._plugins, key=lambda n: self.roles.index(getattr(self._plugins[n], "role")))

    def get(self, name: str) -> T:
        """The plugin named `name`; an unknown name is one line listing the valid ones."""
        if name not in self:   # a name from JSON may be any value: also one line, not a TypeError
            raise self._error(f"unknown {self.kind} {name!r}; expected one of: {', '.join(self.names())}")
        return self._plugins[name]

    __getitem__ = get

    def items(self) -> list[tuple[str, T]]:
        return [(name, self._plugins[name]) for name in self.names()]

    def create(self: Registry[type[U]], name: str, **params: Any) -> U:
        """An instance of the named plugin class; an unknown name, an unknown parameter
        or a value its `__init__` refuses (TypeError, ValueError) is one line."""
        cls = self.get(name)
        accepted = param_names(cls)
        unknown = sorted(set(params) - set(accepted))
        if unknown:
            raise self._error(f"{self.kind} {name!r}: unknown parameter(s) {', '.join(unknown)}; "
                              f"valid: {', '.join(accepted) or 'none'}")
        try:
            return cls(**params)
        except (TypeError, ValueError) as exc:
            raise self._error(f"{self.kind} {name!r}: {exc}") from None

    def __contains__(self, name: object) -> bool:
        self._load()
        return isinstance(name, str) and name in self._plugins

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        self._load()
        return len(self._plugins)

    def _load(self) -> None:
        """Register the group's entry points, once. On a failure the registry stays
        unloaded, so every later use reports the broken plugin again instead of silently
        going on without it."""
        if self._loaded:
            return
        self._loaded = True   # before loading: a plugin's module may use the registry
        for point in entry_points(group=self.group):
            try:
                plugin = point.load()
                if getattr(plugin, self._key, None) != point.name:
                    raise self._error(f"it names a {self.kind} {getattr(plugin, self._key, None)!r}, "
                                      f"not {point.name!r}")
                self.register(plugin)
            except Exception as exc:  # noqa: BLE001 - whatever a plugin's import raises
                self._loaded = False
                reason = _reason(exc, self._error)
                raise self._error(f"{self.kind} plugin {_describe(point)} cannot be loaded: {reason}") from None


def _describe(point: EntryPoint) -> str:
    dist = point.dist
    origin = f"distribution {dist.name} {dist.version}" if dist is not None else "an unknown distribution"
    return f"{point.name!r} ({point.group}: {point.value}, from {origin})"


def _reason(exc: Exception, own: type[Exception]) -> str:
    """The first line of the error, with its type unless it is the caller's own error."""
    line = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, own):
        return line
    return f"{type(exc).__name__}: {line}" if line else type(exc).__name__


def param_names(cls: type) -> list[str]:
    """The parameters of `cls.__init__`, in signature order (*args and **kwargs excluded)."""
    return [p.name for p in list(inspect.signature(cls.__init__).parameters.values())[1:]
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def init_params(obj: object) -> dict[str, Any]:
    """{parameter: value} of `obj` read back from the attributes its `__init__` stores each
    parameter under, as scikit-learn's `get_params` does: what is recorded with results
    cannot drift from what the constructor takes, and a plugin gets it without writing it."""
    return {name: getattr(obj, name) for name in param_names(type(obj))}


def import_submodules(package: str, path: Iterable[str], skip: Collection[str] = ()) -> None:
    """Import every public module of a package (pkgutil's alphabetical order): how the
    built-ins of a kind register, so a new one is one new file and their table order
    does not depend on which module some caller happened to import first."""
    for module in pkgutil.iter_modules(path):
        if not module.name.startswith("_") and module.name not in skip:
            importlib.import_module(f"{package}.{module.name}")
