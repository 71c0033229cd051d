# An unseen RAM module for bounded local adaptation (issue #12): FixtureParams overrides on the RAM fixture's
# defaults (facet0_sim/tasks/ram.py: 0.04 kg, friction 0.35, latch 13000 N/m clicking at 25 N per latch).
# Pass it as cell_sim's fixture_params_file, or `facet0 cell check --fixture-params params/adapt/ram_unseen.yaml`.
part_mass: 0.060               # kg: a heavier module with a heat spreader
part_friction: 0.50            # a rougher edge connector
latch_stiffness: 18000.0       # N/m: stiffer retention clips
latch_thresholds: [27.0, 23.0] # N: the clips click at different forces
