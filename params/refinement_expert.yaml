# refinement_expert: units, ranges and meaning of every key are in facet0_ros/nodes/refinement_expert.py (SCHEMA).
refinement_expert:
  ros__parameters:
    rate_hz: 20.0                 # Hz, decision rate
    backend: scripted             # registry name (entry-point group facet0.policy_backends)
    checkpoint: ""                # checkpoint path of a learned backend; "" = none (scripted)
    device: cpu                   # cpu | cuda: where a learned backend runs
    task: ram
    coarse_max_age_s: 0.5         # s, an older coarse chunk -> pass-through holds
    state_max_age_s: 0.05         # s, an older TCP pose / gripper state -> active mode holds
    expert_view_max_age_s: 0.15   # s, since arrival (scripted backend)
    wrench_history_length: 10     # K ticks of 1/15 s
    wrench_max_gap_s: 0.02        # s, no sample this fresh at the latest tick -> active mode holds
    horizon: 50                   # H rows, fixed by msg_schemas/topics.yaml chunk_layout
    contact_force_n: 1.0          # N, scripted backend's contact threshold for the predicted wrench
    autostart: true
