# coarse_policy: units, ranges and meaning of every key are in facet0_ros/nodes/coarse_policy.py (SCHEMA).
coarse_policy:
  ros__parameters:
    rate_hz: 10.0                 # Hz, decision rate (5-10)
    backend: scripted             # registry name (entry-point group facet0.policy_backends)
    checkpoint: ""                # checkpoint path of a learned backend; "" = none (scripted)
    device: cpu                   # cpu | cuda: where a learned backend runs
    task: ram
    image_max_age_s: 0.2          # s, an older camera frame -> hold (3 frames at 15 Hz)
    state_max_age_s: 0.05         # s, an older TCP pose / gripper state -> hold
    expert_view_max_age_s: 0.15   # s, since arrival (scripted backend)
    wrench_history_length: 10     # K ticks of 1/15 s
    wrench_max_gap_s: 0.02        # s, a tick without a sample this fresh is masked
    horizon: 50                   # H rows, fixed by msg_schemas/topics.yaml chunk_layout
    contact_force_n: 1.0          # N, scripted backend's contact threshold for the predicted wrench
    autostart: true
