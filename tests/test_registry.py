"""bodyx.registry: one registry for every plugin kind. Names are unique, lookups fail in
one line, table order is declared by roles, entry points load once and a broken one
is one line naming it and its distribution; parameters come from `__init__`."""
from __future__ import annotations

from pathlib import Path

import pytest

import bodyx.registry
from bodyx.registry import GROUPS, Registry, init_params


class Oops(Exception):
    """The caller's error class, as bodyx_eval's BodyxError."""


class Plugin:
    def __init__(self, name: str, role: str | None = None) -> None:
        self.name, self.role = name, role

    def __repr__(self) -> str:
        return f"Plugin({self.name!r})"


class Scaled:
    name = "scaled"

    def __init__(self, factor: float = 2.0, offset: int = 0, *args, **kwargs) -> None:
        if factor <= 0:
            raise ValueError(f"factor must be > 0, got {factor}")
        self.factor, self.offset = factor, offset


def registry(**kw) -> Registry:
    return Registry("gadget", Oops, group="bodyx.test-none", **kw)


def test_a_second_object_under_a_taken_name_is_refused_and_the_same_one_is_a_no_op():
    reg = registry()
    first = reg.register(Plugin("a"))
    assert reg.register(first) is first and reg.names() == ["a"]
    with pytest.raises(Oops, match="two gadgets are named 'a'"):
        reg.register(Plugin("a"))
    assert reg["a"] is first


def test_register_is_a_class_decorator():
    reg = registry()

    @reg.register
    class Thing:
        name = "thing"

    assert reg.get("thing") is Thing and "thing" in reg and len(reg) == 1


def test_an_unknown_name_is_one_line_listing_the_valid_ones_in_table_order():
    reg = registry()
    for name in ("b", "a"):
        reg.register(Plugin(name))
    with pytest.raises(Oops) as exc:
        reg.get("z")
    assert str(exc.value) == "unknown gadget 'z'; expected one of: b, a"
    with pytest.raises(Oops, match=r"unknown gadget \[\]; expected one of: b, a"):   # e.g. {"name": []} in JSON
        reg.get([])
    assert [] not in reg


def test_order_is_by_declared_role_then_registration():
    reg = registry(roles=("method", "baseline", "ceiling"))
    for name, role in (("oracle", "ceiling"), ("k", "baseline"), ("ours", "method"), ("a", "baseline")):
        reg.register(Plugin(name, role))
    assert reg.names() == list(reg) == ["ours", "k", "a", "oracle"]
    assert [name for name, _ in reg.items()] == reg.names()
    with pytest.raises(Oops, match="role 'best' is not one of method, baseline, ceiling"):
        reg.register(Plugin("x", "best"))
    plain = registry()
    for name in ("z", "m", "a"):
        plain.register(Plugin(name))
    assert plain.names() == ["z", "m", "a"]   # without roles: registration order


def test_parameters_are_read_back_from_init_and_create_checks_them():
    reg = registry()
    reg.register(Scaled)
    made = reg.create("scaled", factor=3.0)
    assert init_params(made) == {"factor": 3.0, "offset": 0}   # *args/**kwargs are not parameters
    with pytest.raises(Oops, match="gadget 'scaled': unknown parameter.s. gain; valid: factor, offset"):
        reg.create("scaled", gain=1)
    with pytest.raises(Oops, match="gadget 'scaled': factor must be > 0"):
        reg.create("scaled", factor=-1)


def test_every_kind_has_its_own_entry_point_group():
    assert GROUPS == {"attribute": "bodyx.attributes", "classifier": "bodyx.classifiers",
                      "quantizer": "bodyx.quantizers", "writer": "bodyx.writers", "reader": "bodyx.readers"}
    assert Registry("classifier", Oops).group == "bodyx.classifiers"


def installed(root: Path, dist: str, group: str, points: dict[str, str], modules: dict[str, str]) -> None:
    """A distribution as pip would leave it in a site directory: its modules and a
    .dist-info whose entry_points.txt declares `points` in `group`."""
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()))
    for name, source in modules.items():
        (root / f"{name}.py").write_text(source)


def test_entry_points_load_once_on_first_use(tmp_path, monkeypatch):
    installed(tmp_path, "gizmos", "bodyx.test-gizmos", {"gizmo": "gizmo_plugin:GIZMO"},
              {"gizmo_plugin": "class Gizmo:\n    name = 'gizmo'\n\nGIZMO = Gizmo()\n"})
    monkeypatch.syspath_prepend(str(tmp_path))
    calls = []
    real = bodyx.registry.entry_points
    monkeypatch.setattr(bodyx.registry, "entry_points", lambda **kw: calls.append(kw) or real(**kw))
    reg = Registry("gadget", Oops, group="bodyx.test-gizmos")
    reg.register(Plugin("builtin"))
    assert not calls                                  # registering loads nothing
    assert reg.names() == ["builtin", "gizmo"] and type(reg.get("gizmo")).__name__ == "Gizmo"
    assert "gizmo" in reg and calls == [{"group": "bodyx.test-gizmos"}]   # once


@pytest.mark.parametrize("point, source, reason", [
    ("missing_module:THING", None, "ModuleNotFoundError: No module named 'missing_module'"),
    ("bad_plugin:THING", "raise RuntimeError('no GPU here\\nsecond line')", "RuntimeError: no GPU here"),
    ("bad_plugin:THING", "class T:\n    name = 'other'\nTHING = T()\n", "it names a gadget 'other', not 'thing'"),
])
def test_a_broken_entry_point_is_one_line_naming_it_and_its_distribution(tmp_path, monkeypatch, point, source,
                                                                          reason):
    installed(tmp_path, "brokenpkg", "bodyx.test-broken", {"thing": point},
              {} if source is None else {"bad_plugin": source})
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("gadget", Oops, group="bodyx.test-broken")
    for _ in range(2):   # and again on the next use: a broken plugin is never silently skipped
        with pytest.raises(Oops) as exc:
            reg.names()
        message = str(exc.value)
        assert "\n" not in message and exc.value.__cause__ is None and exc.value.__suppress_context__
        assert message == (f"gadget plugin 'thing' (bodyx.test-broken: {point}, from distribution brokenpkg 0.1) "
                           f"cannot be loaded: {reason}")
