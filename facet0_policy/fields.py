"""The checks every config read back from a file shares: its keys are the dataclass's fields, its numbers in
their ranges; and the one loader of a config dataclass from a YAML mapping."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

T = TypeVar("T")


def check_range(owner: str, name: str, value: Any, low: float, high: float, integral: bool = False) -> None:
    """ValueError naming ``owner.name``, the value and the allowed range, unless ``value`` is a finite number (an
    int if ``integral``; never a bool) in [low, high]."""
    kinds = int if integral else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds) or not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{owner}.{name} = {value!r}, allowed [{low}, {high}]")


def load_yaml_config(cls: type[T], path: Path) -> T:
    """The dataclass ``cls`` from the YAML mapping in ``path`` (an unknown key or a non-mapping is a ValueError
    naming the file)."""
    with open(path, encoding="utf-8") as stream:
        raw = yaml.safe_load(stream) or {}
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a mapping of {cls.__name__} fields")
    check_known_fields(cls, raw, str(path))
    return cls(**raw)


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
