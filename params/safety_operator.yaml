# safety_operator: units, ranges and meaning of every key are in facet0_ros/nodes/safety_operator.py (SCHEMA).
# The boxes are facet0_ros.cell_loop.safety_config_for(Cell()) for the default cell (tests check it).
safety_operator:
  ros__parameters:
    decision_rate_hz: 20.0
    workspace_min: [0.25, -0.4, 0.0]          # m
    workspace_max: [0.75, 0.4, 0.45]          # m
    keep_out_enabled: true
    keep_out_min: [0.37000249968751864, -0.1599975003124814, 0.0]   # m
    keep_out_max: [0.6299975003124814, 0.1599975003124814, 0.041999999999999996]   # m
    max_step_translation: 0.01                # m per decision
    max_step_rotation: 0.1                    # rad per decision
    state_timeout_s: 0.1                      # s
    autostart: true
