# arm_driver: units, ranges and meaning of every key are in facet0_ros/nodes/arm_driver.py (SCHEMA).
arm_driver:
  ros__parameters:
    rate_hz: 200.0              # Hz, the timer rate (sample_trigger: timer) and the expected rate in /diagnostics
    command_timeout_s: 0.05     # s, an older effort command -> zero torque (the arm holds itself)
    stamp_source: ros_clock
    sample_trigger: device      # device: one loop pass per sample the device signals; timer: every 1/rate
    autostart: true
    device_segment: facet0
    realtime_priority: 70  # SCHED_FIFO 1-99 when run as its own process; 0 = normal scheduling
