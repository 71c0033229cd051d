"""One check for every config read back from a file: the keys must be the dataclass's fields."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping


def check_known_fields(cls: type, raw: Mapping[str, Any], source: str = "") -> None:
    """ValueError naming the keys of ``raw`` that are not fields of the dataclass ``cls`` (and the known ones).

    Args:
        cls: a dataclass type.
        raw: the mapping read (a file's, a checkpoint's).
        source: what to name in the message (default: the class's name).
    """
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ValueError(f"{source or cls.__name__}: unknown field(s) {unknown}, known: {sorted(known)}")
