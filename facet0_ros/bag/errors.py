"""The one error type the bag tools raise for bad input: a missing, corrupt or foreign bag."""
from __future__ import annotations

from facet0_ros.commands.tooling import ToolError


class BagError(ToolError):
    """A bag, topic or type the tools cannot use; the message is one line meant for the user."""
