"""The name-keyed registry behind the controller targets and the instruments: names
taken once, the unknown-name message, built-ins loaded on first use, entry points
scanned only for a name not registered, and registrations undone after a block."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from cpm_model.core import registry as core_registry
from cpm_model.core.exceptions import InputError
from cpm_model.core.registry import Registry

GROUP = "cpm.test_things"


@dataclass(frozen=True)
class Thing:
    name: str
    value: int = 0


@dataclass(frozen=True)
class Item:
    name: str


A, B = Thing("a"), Thing("b")


class FakeEntryPoint:
    """An entry point of `GROUP` whose `load` returns `obj` and counts its calls."""

    def __init__(self, name: str, obj: object) -> None:
        self.name, self.obj, self.loads = name, obj, 0

    def load(self) -> object:
        self.loads += 1
        return self.obj


@pytest.fixture
def scans(monkeypatch) -> list[str]:
    """The groups `entry_points` was asked for, its group holding one entry point "ep"."""
    asked: list[str] = []
    point = FakeEntryPoint("ep", Thing("ep", 7))

    def entry_points(group: str) -> list[FakeEntryPoint]:
        asked.append(group)
        return [point] if group == GROUP else []

    monkeypatch.setattr(core_registry, "entry_points", entry_points)
    return asked


def test_a_name_is_taken_once_and_the_same_object_again_is_a_no_op():
    things = Registry("thing", Thing)
    assert things.register(A) is A
    assert things.register(A) is A
    with pytest.raises(InputError) as exc:
        things.register(Thing("a", value=1))
    assert str(exc.value) == "thing 'a': already registered"
    assert things.get("a") is A


def test_another_class_is_refused_with_its_name():
    with pytest.raises(InputError) as exc:
        Registry("thing", Thing).register(Item("a"))  # type: ignore[arg-type]
    assert str(exc.value) == "thing: expected a Thing, got Item"
    with pytest.raises(InputError) as exc:
        Registry("item", Item).register(A)  # type: ignore[arg-type]
    assert str(exc.value) == "item: expected an Item, got Thing"


def test_an_unknown_name_lists_the_registered_ones():
    things = Registry("thing", Thing, builtins=lambda: (A, B))
    with pytest.raises(InputError) as exc:
        things.get("c")
    assert str(exc.value) == "thing: unknown 'c' (expected one of a, b)"
    custom = Registry(
        "thing", Thing, builtins=lambda: (A,), unknown="--thing: no {name!r} ({names})"
    )
    with pytest.raises(InputError) as exc:
        custom.get("c")
    assert str(exc.value) == "--thing: no 'c' (a)"


def test_all_is_a_copy_in_registration_order():
    things = Registry("thing", Thing, builtins=lambda: (B,))
    things.register(A)
    listed = things.all()
    assert list(listed) == ["b", "a"] and listed["a"] is A
    listed.clear()
    assert things.get("a") is A


def test_the_built_ins_are_loaded_once_on_first_use():
    calls = []

    def builtins() -> tuple[Thing, ...]:
        calls.append(1)
        return (A, B)

    things = Registry("thing", Thing, builtins=builtins)
    assert calls == []  # not at construction
    assert things.get("b") is B
    assert things.get("a") is A and list(things.all()) == ["a", "b"]
    assert calls == [1]
    first = Registry("thing", Thing, builtins=builtins)
    with pytest.raises(InputError, match="'a': already registered"):
        first.register(Thing("a", value=1))  # a first registration loads them before
    assert len(calls) == 2


def test_a_registered_name_does_not_scan_the_entry_points(scans):
    things = Registry("thing", Thing, builtins=lambda: (A,), group=GROUP)
    assert things.get("a") is A
    things.register(B)
    assert things.get("b") is B
    assert scans == []


def test_an_unregistered_name_is_found_in_the_entry_points(scans):
    things = Registry("thing", Thing, builtins=lambda: (A,), group=GROUP)
    found = things.get("ep")
    assert found == Thing("ep", 7) and scans == [GROUP]
    assert things.get("ep") is found and scans == [GROUP]  # registered by the first scan
    with pytest.raises(InputError, match="expected one of a, ep"):
        things.get("nope")
    assert list(things.all()) == ["a", "ep"]
    assert scans == [GROUP] * 3


def test_an_entry_point_of_a_registered_name_is_not_loaded(monkeypatch):
    point = FakeEntryPoint("a", Thing("a", value=1))  # would clash with A if loaded
    monkeypatch.setattr(core_registry, "entry_points", lambda group: [point])
    things = Registry("thing", Thing, builtins=lambda: (A,), group=GROUP)
    assert things.all() == {"a": A}
    with pytest.raises(InputError, match="unknown 'b'"):
        things.get("b")
    assert point.loads == 0


def test_a_registry_without_a_group_asks_no_entry_points(scans):
    things = Registry("thing", Thing)
    with pytest.raises(InputError, match="thing: unknown 'a'"):
        things.get("a")
    assert things.all() == {} and scans == []


def test_an_installed_distribution_s_entry_point_is_found(tmp_path, monkeypatch):
    """A real dist-info on sys.path, read by importlib.metadata."""
    (tmp_path / "things_plugin.py").write_text(
        "from tests.cpm_model.test_registry import Thing\nTHING = Thing('plugged', 3)\n",
        encoding="utf-8",
    )
    info = tmp_path / "things_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: things-plugin\nVersion: 1.0\n", encoding="utf-8"
    )
    (info / "entry_points.txt").write_text(
        f"[{GROUP}]\nplugged = things_plugin:THING\n", encoding="utf-8"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    things = Registry("thing", Thing, builtins=lambda: (A,), group=GROUP)
    assert things.get("plugged") == Thing("plugged", 3)
    assert list(things.all()) == ["a", "plugged"]


def test_registrations_in_an_isolated_block_are_undone():
    things = Registry("thing", Thing, builtins=lambda: (A,))
    with things.isolated() as inside:
        assert inside is things
        things.register(B)
        assert things.get("b") is B
    assert things.all() == {"a": A}
    with pytest.raises(InputError), things.isolated():
        things.register(B)
        raise InputError("a failing block")
    assert things.all() == {"a": A}
