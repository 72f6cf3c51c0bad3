"""Registries: a name -> builder table whose lookups name the valid choices (docs/training.md "Registries").

Every choice a configuration makes by name (a loss, an actor, a critic, a mixer, a data source, a forecaster) is an
entry of one :class:`Registry`; code never branches on those names. Adding a choice is one entry.

Examples:
    >>> COLOURS = Registry("colour")
    >>> @COLOURS.register("red")
    ... def red():
    ...     return "#f00"
    >>> COLOURS.get("red")()
    '#f00'
    >>> COLOURS.get("blue")
    Traceback (most recent call last):
    ...
    KeyError: "colour = 'blue': must be one of ['red']"
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """An ordered table of named entries.

    Args:
        kind: what the entries are, for messages (e.g. ``"model.actor"``: the config key that names one).
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T] = {}

    def add(self, name: str, entry: T) -> T:
        """Register ``entry`` as ``name`` (a name is registered once)."""
        if name in self._entries:
            raise ValueError(f"{self.kind}: {name!r} is registered twice")
        self._entries[name] = entry
        return entry

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of :meth:`add`."""
        return lambda entry: self.add(name, entry)

    def get(self, name: str) -> T:
        """The entry ``name``; a missing name raises ``KeyError`` listing the valid ones."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise KeyError(f"{self.kind} = {name!r}: must be one of {self.names()}") from None

    def names(self) -> list[str]:
        return list(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def check(self, name: str) -> str:
        """``name`` if registered, else a ``ValueError`` naming the key, the value and the valid choices."""
        if name not in self._entries:
            raise ValueError(f"{self.kind} = {name!r}: must be one of {self.names()}")
        return name
