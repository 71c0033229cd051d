"""Device backends by name: how a driver process reaches its arm, gripper, F/T sensor and cameras.

As ros2_control loads a hardware plugin named in its parameters, a driver's ``device_backend``
parameter names an entry point of the group ``facet0.device_backends``; the entry is a function
``attach(address: str) -> DeviceSet`` (the address is the driver's ``device_segment``). The cell
ships ``shm`` (the MuJoCo cell's shared-memory segment); a real robot is one more entry point::

    [options.entry_points]
    facet0.device_backends =
        my_arm = my_package.devices:attach

Importing this module loads no backend: an entry point is imported only when it is chosen.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, Callable, Iterable

from facet0_sim.registry import PluginRegistry

ENTRY_POINT_GROUP = "facet0.device_backends"
Attach = Callable[[str], Any]  # address -> a DeviceSet (facet0_sim.devices.inprocess.DeviceSet's fields)


def _attach_function(loaded: Any) -> Attach:
    if not callable(loaded):
        raise TypeError(f"is a {type(loaded).__name__}, expected a function attach(address: str) -> DeviceSet")
    return loaded


def device_backends(entry_points: Iterable[Any] | None = None) -> PluginRegistry[Attach]:
    """The registry of device backends (default: the installed packages' entry points)."""
    return PluginRegistry("device backend", ENTRY_POINT_GROUP, _attach_function, entry_points)


@lru_cache(maxsize=1)
def default_device_backends() -> PluginRegistry[Attach]:
    """The installed device backends (read once per process)."""
    return device_backends()
