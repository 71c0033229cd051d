"""The cell launcher: every node of a cell description as its own process."""
