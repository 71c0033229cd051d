"""The assembly suite as data (loads no mujoco): the five tasks of the paper's task table, by name.

Each task module holds its ``SPEC`` (the sub-goal chain), its fixture ``LAYOUT`` and its
``DEFAULT_PARAMS``; ``facet0_sim.fixtures.make_fixture`` builds the MuJoCo fixture from them.
"""
from __future__ import annotations

from typing import Callable

from facet0_sim.registry import Registry
from facet0_sim.tasks import cpu, disk, gpu, lever, ram
from facet0_sim.tasks.layout import FixtureLayout
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec

_MODULES = (ram, cpu, disk, gpu, lever)


def _registry(kind: str, entry: Callable) -> Registry:
    registry: Registry = Registry(kind)
    for module in _MODULES:
        registry.register(module.SPEC.name, entry(module))
    return registry


TASKS: Registry[TaskSpec] = _registry("task", lambda module: module.SPEC)
LAYOUTS: Registry[FixtureLayout] = _registry("task", lambda module: module.LAYOUT)
DEFAULT_PARAMS: Registry[FixtureParams] = _registry("task", lambda module: module.DEFAULT_PARAMS)

__all__ = ["DEFAULT_PARAMS", "LAYOUTS", "TASKS"]
