"""A context no other process can reach, and what a node leaves out in one.

An in-process cell (lockstep) runs its nodes in a context whose participant neither discovers nor is discovered
by other processes. Their parameter and lifecycle services could then only be called from the same process, and
nothing there calls them; each would still be an entity in every wait of the executor (97 in the lockstep cell).
"""
from __future__ import annotations

import os
from typing import Any

import rclpy
from rclpy.context import Context


class IsolatedContext(Context):
    """An rclpy Context made by :func:`isolated_context` (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF for its participant)."""


def isolated_context(domain_id: int | None = None) -> IsolatedContext:
    """A fresh, initialised context whose participant does not discover other processes.

    Args:
        domain_id: the ROS domain (default: ROS_DOMAIN_ID or 0); irrelevant to isolation, kept for tools.
    """
    previous = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"  # read once, when the participant is created
    try:
        context = IsolatedContext()
        domain = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
        rclpy.init(context=context, domain_id=domain)
    finally:
        if previous is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = previous
    return context


def remote_services(context: Any) -> bool:
    """Whether a node in ``context`` starts its parameter and lifecycle services: not in an isolated one."""
    return not isinstance(context, IsolatedContext)
