"""What the lockstep whole-cell tests share: a probe node in the cell, and starting a trial."""
from __future__ import annotations

from typing import Any, Callable

from std_srvs.srv import Trigger

from facet0_ros.lockstep import LockstepCell, sim_time_node
from facet0_ros.plumbing import topics


def probe(holder: dict, name: str = "probe") -> Callable[[Any], Any]:
    """An ``extra_nodes`` factory: a plain node on the cell's clock in its context, kept as ``holder["node"]``."""

    def factory(context: Any) -> Any:
        holder["node"] = sim_time_node(name, context)
        return holder["node"]

    return factory


def start_trial(cell: LockstepCell, node: Any) -> None:
    """Call ``/task_supervisor/start_trial`` from ``node`` and tick the cell until it has started."""
    client = topics.create_client(node, "/task_supervisor/start_trial")
    assert cell.settle(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert cell.run_until(future.done, 0.5) and future.result().success, future.result()
