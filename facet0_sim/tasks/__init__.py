"""The assembly suite: a registry of the five tasks (the paper's task table) and their fixtures."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from facet0_sim.registry import Registry
from facet0_sim.tasks import cpu, disk, gpu, lever, ram
from facet0_sim.tasks.common import AssemblyFixture, FixtureParams, load_fixture_params
from facet0_sim.tasks.spec import TaskSpec

_MODULES = (ram, cpu, disk, gpu, lever)


def _registry(entry: Callable) -> Registry:
    registry: Registry = Registry("task")
    for module in _MODULES:
        registry.register(module.SPEC.name, entry(module))
    return registry


TASKS: Registry[TaskSpec] = _registry(lambda module: module.SPEC)
_FIXTURES: Registry[Callable[[FixtureParams | None], AssemblyFixture]] = _registry(lambda module: module.make)
_DEFAULT_PARAMS: Registry[FixtureParams] = _registry(lambda module: module.DEFAULT_PARAMS)


def default_params(name: str) -> FixtureParams:
    """The task's default FixtureParams."""
    return _DEFAULT_PARAMS.get(name)


def make_fixture(name: str, params: FixtureParams | str | Path | None = None) -> AssemblyFixture:
    """A fresh fixture for task ``name``.

    Args:
        name: one of TASKS (a typo raises KeyError naming the closest task).
        params: FixtureParams, a YAML file of overrides on the task's defaults (e.g. an unseen
            module), or None for the defaults.
    """
    factory = _FIXTURES.get(name)
    if isinstance(params, (str, Path)):
        params = load_fixture_params(params, default_params(name))
    return factory(params)


__all__ = ["TASKS", "AssemblyFixture", "FixtureParams", "default_params", "make_fixture"]
