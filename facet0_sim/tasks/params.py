"""Physical parameters of a task fixture (FixtureParams), validated, overridable from a YAML file."""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml


def check_range(owner: str, name: str, value: float, lo: float, hi: float) -> None:
    """Raise ValueError naming ``owner.name``, its value and [lo, hi] unless ``value`` is finite and within it."""
    if not (np.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{owner}.{name} = {value!r} out of range [{lo}, {hi}]")


@dataclass(frozen=True)
class FixtureParams:
    """Physical parameters of a fixture, overridable per part (e.g. an unseen module from a file).

    Args:
        part_mass: kg, mass of the free part (board and tab together).
        part_friction: sliding friction coefficient of the part against the fixture.
        latch_stiffness: N/m at the press point, the detent's spring before it clicks.
        latch_thresholds: N at the press point, the force that clicks each latch / lever stage, in
            order (one per plunger latch, or per lever stage).
        feeder_noise_xy: m, half-range of the uniform feeder position noise on x and y.
        feeder_noise_yaw: rad, half-range of the uniform feeder yaw noise.
        contact_timeconst: s, solref time constant of part/fixture contacts (>= 2 physics steps).
    """

    part_mass: float
    part_friction: float = 0.4
    latch_stiffness: float = 2.5e4
    latch_thresholds: tuple[float, ...] = ()
    feeder_noise_xy: float = 0.003
    feeder_noise_yaw: float = math.radians(3.0)
    contact_timeconst: float = 0.002

    def __post_init__(self) -> None:
        owner = "FixtureParams"
        object.__setattr__(self, "latch_thresholds", tuple(float(t) for t in self.latch_thresholds))
        check_range(owner, "part_mass", self.part_mass, 1e-3, 5.0)
        check_range(owner, "part_friction", self.part_friction, 0.05, 2.0)
        check_range(owner, "latch_stiffness", self.latch_stiffness, 1e3, 1e6)
        for i, threshold in enumerate(self.latch_thresholds):
            check_range(owner, f"latch_thresholds[{i}]", threshold, 0.5, 400.0)
        check_range(owner, "feeder_noise_xy", self.feeder_noise_xy, 0.0, 0.01)
        check_range(owner, "feeder_noise_yaw", self.feeder_noise_yaw, 0.0, 0.2)
        check_range(owner, "contact_timeconst", self.contact_timeconst, 0.002, 0.05)

    def with_overrides(self, overrides: Mapping[str, Any]) -> FixtureParams:
        """A copy with ``overrides`` applied; an unknown key raises naming the closest field."""
        names = [f.name for f in dataclasses.fields(self)]
        for key in overrides:
            if key not in names:
                close = difflib.get_close_matches(key, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise KeyError(f"unknown FixtureParams field {key!r}{hint}")
        return dataclasses.replace(self, **dict(overrides))


def load_fixture_params(path: str | Path, base: FixtureParams) -> FixtureParams:
    """Read a YAML mapping of FixtureParams fields (e.g. an unseen module) on top of ``base``."""
    loaded = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(loaded, Mapping):
        raise ValueError(f"{path}: expected a mapping of FixtureParams fields, got {type(loaded).__name__}")
    return base.with_overrides(loaded)
