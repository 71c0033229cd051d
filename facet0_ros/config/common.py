"""Parameters many nodes share, as field factories for their config dataclasses."""
from __future__ import annotations

from typing import Any

from msg_schemas.params import param


def autostart() -> Any:
    return param(True, "configure and activate at start-up (no lifecycle manager needed)")


def device_segment() -> Any:
    return param("facet0", "when run as its own process: the address the device backend attaches to (for shm, "
                           "the shared-memory segment cell_sim serves)")


def device_attach_timeout() -> Any:
    return param(60.0, "when run as its own process: how long to keep trying to attach to the device segment "
                       "(cell_sim creates it; on a cold machine that takes seconds) before failing start-up",
                 unit="s", range=(1.0, 600.0))


def sample_trigger() -> Any:
    return param("device", "device: run the loop when the device signals a new sample (shared-memory devices), "
                           "falling back to the rate_hz timer for a device that cannot signal; timer: always the timer",
                 choices=("device", "timer"))


def stamp_source() -> Any:
    return param("ros_clock", "header stamps from the node's clock (sim time under use_sim_time) or the "
                              "device's sample time", choices=("ros_clock", "device"), live=True)


def realtime_priority(default: int) -> Any:
    return param(default, "when run as its own process: 1-99 runs it (and the middleware threads it starts) under "
                          "SCHED_FIFO at this priority, ahead of every ordinary process; 0 keeps the normal scheduler",
                 range=(0, 99))


def device_backend() -> Any:
    return param("shm", "when run as its own process: the device backend, by name (entry-point group "
                        "facet0.device_backends; shm: the MuJoCo cell's shared memory). A real robot is one "
                        "more registered backend and this parameter")
