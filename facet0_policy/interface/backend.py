"""The policy protocol, what every backend is built from, and the registry of backends by name (entry-point group
``facet0.policy_backends``).

A backend joins by declaring an entry point in its package's metadata (``setup.cfg``)::

    [options.entry_points]
    facet0.policy_backends =
        flow = facet0_policy.coarse.backend:ENTRY

whose object is a :class:`BackendEntry` (or a bare factory ``BackendConfig -> Policy``). The
registry lists the names without importing anything and loads an entry point only when its
backend is asked for, so listing backends never imports torch, rclpy or mujoco.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Protocol, runtime_checkable

import numpy as np

from facet0_policy.interface.chunk import HORIZON, ROW_PERIOD_S
from facet0_policy.interface.observation import PolicyObservation
from facet0_sim.registry import PluginRegistry

ENTRY_POINT_GROUP = "facet0.policy_backends"
DEVICES = ("cpu", "cuda")  # what BackendConfig.device and the nodes' `device` parameter accept


@runtime_checkable
class Policy(Protocol):
    """A policy: one chunk per decision from the observation; ``reset()`` between trials."""

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        """The (H, 13) action–wrench chunk for ``observation`` (absolute targets and wrenches in physical
        units, the chunk layout); row 0 is due at ``observation.time_s``. Raises :class:`MissingInput`
        when an input it needs is absent (the node then holds)."""
        ...

    def reset(self) -> None:
        """Forget the trial (recurrent state, scripts)."""
        ...


class MissingInput(LookupError):
    """The observation lacks an input this backend needs; the node holds instead of faulting."""


@dataclass(frozen=True)
class BackendConfig:
    """What every backend is built from.

    Args:
        task: the task the policy runs (a name of facet0_sim.tasks.TASKS; the nodes' schema and a
            backend that needs the task check it: the interface does not import the task suite).
        horizon: H, rows per chunk, [1, 1000].
        row_period_s: s between chunk rows (the data timeline), (0, 1].
        contact_force_n: N, a measured force at or above this counts as contact, (0, 100].
        checkpoint: path of a learned backend's checkpoint ("" for none); a non-empty path must exist.
        device: where a learned backend runs: one of DEVICES, or "cuda:N" for one GPU.
        guidance_scale: s of classifier-free guidance for a value-refined coarse policy, [0, 10] (0: the
            unguided policy exactly; > 0 needs a checkpoint trained with the positive tag).
    """

    task: str = "ram"
    horizon: int = HORIZON
    row_period_s: float = ROW_PERIOD_S
    contact_force_n: float = 1.0
    checkpoint: str = ""
    device: str = "cpu"
    guidance_scale: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.task, str) and self.task):
            raise ValueError(f"BackendConfig.task = {self.task!r}, expected a task name")
        if not 1 <= self.horizon <= 1000:
            raise ValueError(f"BackendConfig.horizon = {self.horizon}, allowed [1, 1000]")
        if not (math.isfinite(self.row_period_s) and 0.0 < self.row_period_s <= 1.0):
            raise ValueError(f"BackendConfig.row_period_s = {self.row_period_s} s, allowed (0, 1]")
        if not (math.isfinite(self.contact_force_n) and 0.0 < self.contact_force_n <= 100.0):
            raise ValueError(f"BackendConfig.contact_force_n = {self.contact_force_n} N, allowed (0, 100]")
        if self.checkpoint and not Path(self.checkpoint).exists():
            raise ValueError(f"BackendConfig.checkpoint = {self.checkpoint!r}: no such file or directory")
        if not (math.isfinite(self.guidance_scale) and 0.0 <= self.guidance_scale <= 10.0):
            raise ValueError(f"BackendConfig.guidance_scale = {self.guidance_scale}, allowed [0, 10]")
        if not (isinstance(self.device, str) and is_device(self.device)):
            raise ValueError(f"BackendConfig.device = {self.device!r}, allowed {list(DEVICES)} or 'cuda:N'")


def is_device(device: str) -> bool:
    """True for a device BackendConfig accepts ("cpu", "cuda", "cuda:0", ...)."""
    kind, _, index = device.partition(":")
    return device in DEVICES or (kind == "cuda" and index.isdigit())


@dataclass(frozen=True)
class BackendEntry:
    """A registered backend.

    Args:
        factory: config -> a Policy.
        privileged: the backend reads the sim's privileged ``/sim/expert_view`` (the node then subscribes it
            and fills ``observation.privileged`` and ``observation.scene_features``): the scripted expert, and a
            *privileged learned* backend (``flow-state``: a student on the privileged scene features, an upper
            bound for the image policy; its presets and results rows are marked privileged, and it is never the
            default or the ``learned`` policy). Any other learned backend never reads it.
        description: one line for listings.
        views: camera views the backend reads in the refinement slot besides the wrist view (the refinement
            node subscribes them; e.g. the local actor, which encodes the coarse model's three views).
        cameras: the backend reads camera frames at all (the plain loop renders none while no slot's backend
            does and no bag records them: the scripted expert, the pass-through and the state student).
    """

    factory: Callable[[BackendConfig], Policy]
    privileged: bool = False
    description: str = ""
    views: tuple[str, ...] = ()
    cameras: bool = True


def _backend_entry(loaded: Any) -> BackendEntry:
    """What an entry point of the group may hold: a BackendEntry, or a bare factory."""
    if isinstance(loaded, BackendEntry):
        return loaded
    if callable(loaded):
        return BackendEntry(loaded)
    raise TypeError(f"is a {type(loaded).__name__}, expected a BackendEntry or a factory BackendConfig -> Policy")


class BackendRegistry(PluginRegistry[BackendEntry]):
    """Backends by name: refuses duplicates, suggests the closest name on a typo, loads entry points lazily.

    Args:
        entry_points: objects with ``name``, ``value`` and ``load()`` (``importlib.metadata.EntryPoint``);
            None: the installed packages' entry points in ENTRY_POINT_GROUP.
    """

    def __init__(self, entry_points: Iterable[Any] | None = None) -> None:
        super().__init__("policy backend", ENTRY_POINT_GROUP, _backend_entry, entry_points)

    def make(self, name: str, config: BackendConfig) -> Policy:
        """A new backend ``name`` built from ``config`` (TypeError if the factory's product is not a Policy)."""
        policy = self.get(name).factory(config)
        if not isinstance(policy, Policy):
            raise TypeError(f"policy backend {name!r} built a {type(policy).__name__}, which lacks infer() or reset()")
        return policy


@lru_cache(maxsize=1)
def default_backends() -> BackendRegistry:
    """The registry of the installed packages' backends (read once per process)."""
    return BackendRegistry()


def make_backend(name: str, config: BackendConfig, registry: BackendRegistry | None = None) -> Policy:
    """The backend registered as ``name`` (a typo raises KeyError naming the closest name).

    Args:
        name: a registry name.
        config: what it is built from.
        registry: where to look (default: :func:`default_backends`).
    """
    return (registry or default_backends()).make(name, config)
