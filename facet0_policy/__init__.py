"""Learned policies of the Facet-0 method (torch); filled in by the policy issues."""
