"""Demonstrations: expert episodes recorded as bags (``facet0 demos record``), with recovery perturbations."""
