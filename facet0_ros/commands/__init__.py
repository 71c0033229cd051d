"""The ``facet0`` commands: the CLI, run, cell check, evaluate, adapt, refine, their tooling and workers."""
