"""Learned policies of the Facet-0 method (torch, filled in by the policy issues) and the light policy interface they
share with the nodes (:mod:`facet0_policy.interface`); importing the package loads no torch."""
