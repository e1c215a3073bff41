"""Name-keyed registries of extension objects (controller targets, instruments).

A `Registry` holds the objects of one class by their ``name``: the built-in ones,
added by a loader on first use (so that reading the registry's module imports none of
their code), those registered from Python, and those a distribution names in an
entry-point group, loaded when a name is not found or the whole registry is listed.
A name is taken once: registering another object under it is an InputError, the same
object again is a no-op.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from importlib.metadata import entry_points
from typing import Generic, Protocol, TypeVar

from cpm_model.core.exceptions import InputError

__all__ = ["Named", "Registry", "UNKNOWN"]


class Named(Protocol):
    """What a registry holds: an object with a ``name``."""

    @property
    def name(self) -> str:
        """The name it is registered under."""
        ...


_T = TypeVar("_T", bound=Named)

UNKNOWN = "{kind}: unknown {name!r} (expected one of {names})"
"""The default message of an unknown name (``names``: the registered ones, comma-separated)."""


class Registry(Generic[_T]):
    """The objects of class `cls` by name.

    kind: the label of the messages ("target", "instrument"); builtins: returns the
    built-in objects, called once, on first use (None: none); group: the entry-point
    group whose objects are loaded when a name is not registered, or on `all` (None:
    none); unknown: the message of an unknown name, a `str.format` template of
    ``kind``, ``name`` and ``names``.
    """

    def __init__(
        self,
        kind: str,
        cls: type[_T],
        *,
        builtins: Callable[[], Iterable[_T]] | None = None,
        group: str | None = None,
        unknown: str = UNKNOWN,
    ) -> None:
        self.kind = kind
        self.cls = cls
        self.group = group
        self.unknown = unknown
        self._builtins = builtins
        self._entries: dict[str, _T] | None = None

    def _loaded(self) -> dict[str, _T]:
        """The entries, the built-in ones added on the first call."""
        if self._entries is None:
            entries: dict[str, _T] = {}
            for entry in self._builtins() if self._builtins else ():
                self._add(entries, entry)
            self._entries = entries
        return self._entries

    def _add(self, entries: dict[str, _T], new: _T) -> _T:
        if not isinstance(new, self.cls):
            article = "an" if self.cls.__name__[:1].lower() in "aeiou" else "a"
            raise InputError(
                f"{self.kind}: expected {article} {self.cls.__name__}, got {type(new).__name__}"
            )
        known = entries.get(new.name)
        if known is not None and known is not new:
            raise InputError(f"{self.kind} {new.name!r}: already registered")
        entries[new.name] = new
        return new

    def register(self, new: _T) -> _T:
        """Add `new` (returned); InputError if it is not a `cls` or its name is taken by
        another object."""
        return self._add(self._loaded(), new)

    def _scan(self) -> dict[str, _T]:
        """The entries, with those of the entry-point group not yet registered."""
        entries = self._loaded()
        if self.group is not None:
            for ep in entry_points(group=self.group):
                if ep.name not in entries:
                    self.register(ep.load())
        return entries

    def all(self) -> dict[str, _T]:
        """The registered objects and those of the entry-point group, by name (a copy)."""
        return dict(self._scan())

    def get(self, name: str) -> _T:
        """The object `name`: a registered one without a scan of the entry points (the
        scan takes ~15 ms), else one of theirs; InputError listing the names otherwise."""
        entries = self._loaded()
        if name in entries:
            return entries[name]
        entries = self._scan()
        if name not in entries:
            names = ", ".join(entries)
            raise InputError(self.unknown.format(kind=self.kind, name=name, names=names))
        return entries[name]

    @contextmanager
    def isolated(self) -> Iterator[Registry[_T]]:
        """A block whose registrations are undone at its end (tests): the registry as it
        was, the built-in ones loaded, is restored on leaving."""
        saved = dict(self._loaded())
        try:
            yield self
        finally:
            self._entries = saved
