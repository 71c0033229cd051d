"""The ROS domain a cell runs on: its own, unseen by the network and by other cells on the machine.

``facet0 run`` and ``facet0 launch`` keep discovery on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE =
LOCALHOST``) unless the user set a range. A ``ROS_DOMAIN_ID`` the user set is always used (that is
how the topic tools watch a run), but a second cell refuses to start on a domain where one already
runs; with none set, the run picks a domain nobody uses and says which.
"""
from __future__ import annotations

import os
import time
from typing import Callable, MutableMapping

import rclpy
from rclpy.context import Context

DOMAIN_ID = "ROS_DOMAIN_ID"
DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DISCOVERY_WAIT_S = 4.0  # loopback discovery of a running cell's nodes, on a loaded 2-core machine
CELL_NODES = frozenset({"cell_sim", "task_supervisor"})
_AUTO_DOMAINS = range(1, 102)  # 0 is everybody's default; 101 is the last with the standard port mapping


class DomainBusy(RuntimeError):
    """Another cell already runs on the requested domain."""


def nodes_on_domain(domain_id: int, wait_s: float = DISCOVERY_WAIT_S) -> set[str]:
    """The names of the nodes discovered on ``domain_id`` within ``wait_s`` (sooner once a cell node shows)."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = rclpy.create_node("facet0_domain_probe", context=context)
        try:
            deadline = time.monotonic() + wait_s
            names: set[str] = set()
            while time.monotonic() < deadline and not names & CELL_NODES:
                names.update(node.get_node_names())
                time.sleep(0.1)
            names.discard("facet0_domain_probe")
            return names
        finally:
            node.destroy_node()
    finally:
        context.try_shutdown()


def choose_domain(env: MutableMapping[str, str] = os.environ,
                  probe: Callable[[int], set[str]] = nodes_on_domain,
                  say: Callable[[str], None] = lambda line: None) -> int:
    """Set ``env``'s discovery range and domain for a cell; the domain id.

    Raises:
        DomainBusy: the user's ROS_DOMAIN_ID already has a cell on it, or no free domain was found.
    """
    env.setdefault(DISCOVERY_RANGE, "LOCALHOST")
    if env.get(DOMAIN_ID, "").strip():
        domain_id = int(env[DOMAIN_ID])
        cell = probe(domain_id) & CELL_NODES
        if cell:
            raise DomainBusy(f"{DOMAIN_ID}={domain_id} already has a cell on it (nodes {sorted(cell)} answer); "
                             f"stop it, or choose another {DOMAIN_ID} (or unset it to let the run pick one)")
        say(f"using {DOMAIN_ID}={domain_id} (set by you), discovery {env[DISCOVERY_RANGE]}")
        return domain_id
    first = os.getpid() % len(_AUTO_DOMAINS)
    for k in range(len(_AUTO_DOMAINS)):
        domain_id = _AUTO_DOMAINS[(first + k) % len(_AUTO_DOMAINS)]
        if not probe(domain_id):
            env[DOMAIN_ID] = str(domain_id)
            say(f"using {DOMAIN_ID}={domain_id} (free; set {DOMAIN_ID} to watch it with 'facet0 topic'), "
                f"discovery {env[DISCOVERY_RANGE]}")
            return domain_id
    raise DomainBusy(f"no free ROS domain among {_AUTO_DOMAINS.start}..{_AUTO_DOMAINS.stop - 1}")
