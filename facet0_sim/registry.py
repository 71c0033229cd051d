"""Named registries that refuse duplicates and suggest the closest name on a typo; plugins from entry points."""
from __future__ import annotations

import difflib
from importlib import metadata
from typing import Any, Callable, Generic, Iterable, Iterator, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps names to entries; ``get`` raises ``KeyError`` naming the closest known name.

    Args:
        kind: what the entries are, for error messages ("task", "preset").
    """

    def __init__(self, kind: str) -> None:
        self._kind = kind
        self._entries: dict[str, T] = {}

    def register(self, name: str, entry: T) -> T:
        if name in self._entries:
            raise ValueError(f"{self._kind} {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def replace(self, name: str, entry: T) -> None:
        """Swap the entry of a registered ``name`` (a plugin once it is loaded)."""
        self.get(name)
        self._entries[name] = entry

    def get(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            close = difflib.get_close_matches(name, self._entries, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            known = ", ".join(sorted(self._entries))
            raise KeyError(f"unknown {self._kind} {name!r} (known: {known}){hint}") from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)


class PluginRegistry(Generic[T]):
    """Entries by name from an entry-point group, loaded on first use; in-process additions too.

    The way ros2_control finds hardware plugins: a package declares ``name = module:object`` under
    ``group`` in its metadata, and a parameter picks it by name. Listing names imports nothing.

    Args:
        kind: what the entries are, for error messages ("policy backend", "device backend").
        group: the entry-point group.
        coerce: loaded object -> the entry; raises TypeError saying what it is and what was expected
            ("is a int, expected ..."), which the registry prefixes with the name and entry point.
        entry_points: objects with ``name``, ``value`` and ``load()`` (``importlib.metadata.EntryPoint``);
            None: the installed packages' entry points in ``group``.
    """

    def __init__(self, kind: str, group: str, coerce: Callable[[Any], T],
                 entry_points: Iterable[Any] | None = None) -> None:
        self._kind, self._group, self._coerce = kind, group, coerce
        self._sources: dict[str, str] = {}
        self._pending: dict[str, Any] = {}
        self._entries: Registry[T | None] = Registry(kind)
        for entry_point in metadata.entry_points(group=group) if entry_points is None else entry_points:
            self._add(entry_point.name, f"{entry_point.name} = {entry_point.value}", None)
            self._pending[entry_point.name] = entry_point

    def _add(self, name: str, source: str, entry: T | None) -> None:
        if name in self._sources:
            raise ValueError(f"{self._kind} {name!r} is already registered ({self._sources[name]}); refusing {source}")
        self._sources[name] = source
        self._entries.register(name, entry)

    def register(self, name: str, entry: T) -> T:
        """Add an entry in-process (tests, notebooks); a taken name raises ValueError."""
        self._add(name, f"{entry!r} (registered in-process)", entry)
        return entry

    def get(self, name: str) -> T:
        """The entry registered as ``name``, loading its entry point on first use.

        Raises:
            KeyError: an unknown name (naming the closest known one), or nothing registered at all.
        """
        if not self._sources:
            raise KeyError(f"unknown {self._kind} {name!r}: none are registered (entry-point group {self._group!r} "
                           "is empty: is the package installed? pip install -e .)")
        entry = self._entries.get(name)
        if entry is None:
            try:
                entry = self._coerce(self._pending[name].load())
            except TypeError as error:
                raise TypeError(f"{self._kind} {name!r}: entry point {self._sources[name]} {error}") from None
            del self._pending[name]
            self._entries.replace(name, entry)
        return entry

    def names(self) -> tuple[str, ...]:
        """The registered names (loads nothing)."""
        return self._entries.names()

    def __contains__(self, name: object) -> bool:
        return name in self._sources

    def __len__(self) -> int:
        return len(self._sources)
