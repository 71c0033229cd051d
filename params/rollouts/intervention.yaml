# The envelope of a policy rollout's sub-goal: outside it the supervisor (the scripted expert standing in for a
# person) takes over (facet0_ros/demos/intervention.py; facet0 rollouts collect --intervene).
stall_s:                  # s a sub-goal may be in force: about 1.5x the scripted expert's 90th percentile over 20
  pick: 8.0               # held-out trials per task, the longest task's where they differ (RAM's press 17.4 s)
  hold: 5.0
  rotate: 3.0
  align: 11.0
  place: 4.0
  push: 16.0
  press: 26.0
off_axis_fraction: 0.5    # of the sub-goal's F_max, across the task frame's z axis
lateral_error_m: 0.0015   # the chamfer: a part this far off its seat's axis at the entrance jams
near_entrance_m: 0.003    # the lateral check starts this far above the entrance ...
near_axis_m: 0.02         # ... and this close to its axis (align, place, push, press only)
recover_s: 1.0            # after a force or lateral breach, the supervisor drives at least this long
grace_s: 0.0              # s between seeing a breach and taking over (facet0 cell evaluate --supervised --grace S sets it)
