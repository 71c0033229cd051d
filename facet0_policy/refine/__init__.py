"""Value-guided refinement (the paper's "Value-Guided Policy Refinement"): the step reward from the judge's
verdicts (:mod:`~facet0_policy.refine.reward`) and contact-selective credit (:mod:`~facet0_policy.refine.credit`)."""
