# task_supervisor: units, ranges and meaning of every key are in facet0_ros/nodes/task_supervisor.py (SCHEMA).
task_supervisor:
  ros__parameters:
    task: ram
    trial_timeout_s: 40.0       # s, a trial not complete by then ends as failed
    check_rate_hz: 20.0         # Hz, timeout check
    tare_after_pick: true
    tare_at_start: true
    autostart: true
