# coarse_policy: generated from the declarations in facet0_ros/config/coarse_policy.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
coarse_policy:
  ros__parameters:
    rate_hz: 10.0  # [Hz] decision rate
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
    image_max_age_s: 0.2  # [s] a camera view whose latest frame is older than this is stale: the node holds
    execution_horizon_s: 0.0  # [s] a new chunk only once the one in force has run this long (0: a new chunk at every decision); a learned chunk's first rows carry little motion, and replaced at 10 Hz they can stall the arm
    guidance_scale: 0.0  # s of classifier-free guidance of a value-refined flow policy: the chunk's flow follows v_u + s (v_c - v_u), two branches per step (0: the unguided policy exactly, one branch)
