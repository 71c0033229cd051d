# task_supervisor: generated from the declarations in facet0_ros/config/task_supervisor.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
task_supervisor:
  ros__parameters:
    task: ram  # the task whose sub-goal chain is run (must be the cell's) {ram, cpu, disk, gpu, lever}
    trial_timeout_s: 40.0  # [s] a trial not complete after this long (node clock) ends as failed (live)
    check_rate_hz: 20.0  # [Hz] rate of the timeout check
    tare_after_pick: true  # tare the F/T once a pick completes, so the part's weight is not read as contact (live)
    tare_at_start: true  # tare the F/T when a trial starts (the tool is free at the home posture) (live)
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
