# refinement_expert: generated from the declarations in facet0_ros/config/refinement_expert.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
refinement_expert:
  ros__parameters:
    rate_hz: 20.0  # [Hz] decision rate
    backend: scripted  # policy backend by registry name (entry-point group facet0.policy_backends)
    checkpoint: ''  # path of the backend's checkpoint; empty for a backend without weights (a non-empty path must exist)
    device: cpu  # where a learned backend runs inference {cpu, cuda}
    task: ram  # the task the policy runs {ram, cpu, disk, gpu, lever}
    state_max_age_s: 0.05  # [s] a TCP pose or gripper state older than this is stale: the node holds
    expert_view_max_age_s: 0.15  # [s] a privileged /sim/expert_view older than this (since arrival) is not used
    wrench_history_length: 10  # K, ticks of /ft/wrench history on the 15 Hz data timeline
    wrench_max_gap_s: 0.02  # [s] a history tick whose latest wrench sample is older than this is masked
    horizon: 50  # H, rows per chunk; must equal the contract's chunk_layout.horizon
    contact_force_n: 1.0  # [N] scripted backend: a measured force at or above this is contact (the predicted wrench is then the reaction to the sub-goal's setpoint)
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
    coarse_max_age_s: 0.5  # [s] a coarse chunk stamped longer ago than this is stale: pass-through holds
    image_max_age_s: 0.2  # [s] a wrist frame older than this is stale: a backend that reads the wrist view (flow-refine) holds
