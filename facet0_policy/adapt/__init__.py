"""Bounded local policy adaptation to a changed part: the FACET bottleneck, the local actor and TD3
(``facet0_policy.adapt.actor``, ``facet0_policy.adapt.td3``)."""
