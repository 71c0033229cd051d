"""The one error type the bag tools raise for bad input: a missing, corrupt or foreign bag."""
from __future__ import annotations


class BagError(Exception):
    """A bag, topic or type the tools cannot use; the message is one line meant for the user."""
