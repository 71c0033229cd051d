# cell_sim: generated from the declarations in facet0_ros/config/cell_sim.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
cell_sim:
  ros__parameters:
    task: ram  # the task fixture on the chassis {ram, cpu, disk, gpu, lever}
    mode: realtime  # realtime: shared-memory devices, paced to the wall clock; lockstep: stepped per /clock tick {realtime, lockstep}
    base_seed: 0  # trial k (k = 0, 1, ...) resets with seed base_seed + k unless 'seed' is set
    seed: -1  # seed of the next reset; -1 uses base_seed + the reset count (live)
    fixture_params_file: ''  # YAML of fixture overrides (an unseen module variant); empty for the task's defaults
    judge_rate_hz: 15.0  # [Hz] rate of /task/judge (the judge itself runs every control period)
    expert_view_rate_hz: 20.0  # [Hz] rate of /sim/expert_view (the decision rate)
    frame_rate_hz: 15.0  # [Hz] realtime: rate at which camera frame sets are rendered into shared memory
    torque_timeout_s: 0.05  # [s] realtime: device time without a fresh torque command before the server commands zero
    max_catch_up_steps: 4  # [steps] realtime: control periods one timer pass may step to catch up with the wall clock; a larger backlog is dropped (the realtime factor then falls below 1)
    device_segment: facet0  # realtime: the shared-memory segment the drivers attach to
    realtime_priority: 60  # when run as its own process: 1-99 runs it (and the middleware threads it starts) under SCHED_FIFO at this priority, ahead of every ordinary process; 0 keeps the normal scheduler
    fault_ft: none  # inject an F/T fault in the fault window: stop (no new sample), nan (NaN force and torque), saturate (full scale, flagged saturated); docs/faults.md {none, stop, nan, saturate} (live)
    fault_camera: none  # inject a camera fault in the fault window: stall (the last frame set repeats, no new one) {none, stall} (live)
    fault_start_s: 0.0  # [s] the fault window opens this long after the trial's reset (sim time) (live)
    fault_duration_s: 600.0  # [s] the fault window closes this long after it opened (live)
