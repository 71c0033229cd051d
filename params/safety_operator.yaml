# safety_operator: generated from the declarations in facet0_ros/config/safety_operator.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
safety_operator:
  ros__parameters:
    decision_rate_hz: 20.0  # [Hz] one safety step per decision: on a new chunk, else at this rate on the held chunk
    workspace_min: [0.25, -0.4, 0.0]  # [m] lower corner of the workspace box (base frame)
    workspace_max: [0.75, 0.4, 0.5]  # [m] upper corner of the workspace box (base frame; the home posture's TCP, 0.467 m up, lies inside)
    keep_out_enabled: true  # gate free-space targets around the keep-out box
    keep_out_min: [0.37, -0.16, 0.0]  # [m] lower corner of the keep-out box over the chassis
    keep_out_max: [0.63, 0.16, 0.042]  # [m] upper corner of the keep-out box; its z is the height free space stays above
    max_step_translation: 0.01  # [m] the most the safe target translates per decision
    max_step_rotation: 0.1  # [rad] the most the safe target rotates per decision
    ft_loss_stop_s: 0.2  # [s] no usable /ft/wrench for this long during a contact-critical sub-goal: protective stop (cause ft_fault; the trial ends as ft_fault); /safety/reset is refused until the stream is back (live)
    state_timeout_s: 0.1  # [s] a measured TCP pose or gripper state older than this: no step (the last target holds) (live)
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
