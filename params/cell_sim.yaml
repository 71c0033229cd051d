# cell_sim: units, ranges and meaning of every key are in facet0_ros/nodes/cell_sim.py (SCHEMA).
cell_sim:
  ros__parameters:
    task: ram
    mode: realtime              # realtime: shm devices, wall-clock pacing; lockstep: stepped per /clock tick
    base_seed: 0                # trial k resets with base_seed + k
    seed: -1                    # >= 0: the next reset's seed
    fixture_params_file: ""     # YAML of fixture overrides (unseen module); "" = the task's defaults
    judge_rate_hz: 15.0         # Hz, /task/judge (the judge runs every control period)
    expert_view_rate_hz: 20.0   # Hz, /sim/expert_view
    frame_rate_hz: 15.0         # Hz, camera frame sets into shared memory
    torque_timeout_s: 0.05      # s, no fresh torque command -> the server commands zero
    max_catch_up_steps: 4       # control periods one timer pass may step to catch up
    device_segment: facet0
    realtime_priority: 60  # SCHED_FIFO 1-99 when run as its own process; 0 = normal scheduling
