"""Training the learned policies from a built dataset: ``facet0 train {coarse,refinement}`` (:mod:`.cli`)."""
