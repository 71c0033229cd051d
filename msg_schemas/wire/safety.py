"""The protective stop's latched state, ``/safety/stop_state`` (diagnostic_msgs/DiagnosticStatus), and its services.

Layout in ``msg_schemas/topics.yaml``: name ``protective_stop``, hardware_id ``safety_operator``,
level ERROR while stopped and OK while released, message the reason, values ``stopped``, ``since_s``
(node clock when the state last changed, float repr), ``stops`` (stops since the node was configured)
and ``cause`` (who raised the stop in force or last in force: one of STOP_CAUSES).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from msg_schemas.wire.fields import (
    STATUS_OK,
    StatusFields,
    format_value,
    parse_flag,
    parse_float,
    parse_int,
    require,
    status_values,
)

STOP_STATE = "/safety/stop_state"
STOP_SERVICE = "/safety/stop"
STOP_RESET_SERVICE = "/safety/reset"
STOP_STATE_NAME = "protective_stop"
STATUS_ERROR = 2  # diagnostic_msgs/DiagnosticStatus.ERROR
STOP_REQUESTED = "requested"  # on /safety/stop
STOP_FT_FAULT = "ft_fault"  # by the safety operator: the F/T wrench missing too long on a contact-critical sub-goal
STOP_CAUSES = (STOP_REQUESTED, STOP_FT_FAULT)


@dataclass(frozen=True)
class StopState:
    """Whether a protective stop is in force.

    Args:
        stopped: True from a ``/safety/stop`` until a ``/safety/reset``.
        reason: why the state last changed (e.g. "requested on /safety/stop").
        since_s: s, the publishing node's clock (sim time under use_sim_time) when it changed.
        stops: how many stops were raised since the node was configured.
        cause: who raised the latest stop, one of STOP_CAUSES.
    """

    stopped: bool
    reason: str
    since_s: float
    stops: int
    cause: str = STOP_REQUESTED

    def __post_init__(self) -> None:
        if self.cause not in STOP_CAUSES:
            raise ValueError(f"StopState.cause {self.cause!r}, allowed {STOP_CAUSES}")


def encode_stop_state(state: StopState, hardware_id: str = "safety_operator") -> StatusFields:
    """``/safety/stop_state``: level ERROR while stopped, OK while released."""
    values = {"stopped": format_value(state.stopped), "since_s": format_value(float(state.since_s)),
              "stops": format_value(int(state.stops)), "cause": state.cause}
    return StatusFields(STOP_STATE_NAME, state.reason, hardware_id, values,
                        STATUS_ERROR if state.stopped else STATUS_OK)


def decode_stop_state(msg: Any) -> StopState:
    """Decode ``/safety/stop_state``; ValueError naming the bad value."""
    if msg.name != STOP_STATE_NAME:
        raise ValueError(f"{STOP_STATE}: name {msg.name!r}, expected {STOP_STATE_NAME!r}")
    values = status_values(msg)
    return StopState(stopped=parse_flag(require(values, "stopped", STOP_STATE), "stopped"), reason=msg.message,
                     since_s=parse_float(require(values, "since_s", STOP_STATE), "since_s"),
                     stops=parse_int(require(values, "stops", STOP_STATE), "stops"),
                     cause=require(values, "cause", STOP_STATE))
