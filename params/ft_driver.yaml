# ft_driver: units, ranges and meaning of every key are in facet0_ros/nodes/ft_driver.py (SCHEMA).
ft_driver:
  ros__parameters:
    sample_rate_hz: 200.0       # Hz, the device rate (the sim publishes one sample per 5 ms control period); the filter is designed for it
    tool_mass: 0.86             # kg, hand + fingers distal of ft_site (Cell.tool_mass())
    tool_com: [-0.00849, 0.0, 0.04726]   # m, in the ft_site frame (Cell.tool_com())
    gravity: [0.0, 0.0, -9.81]  # m/s², base frame
    raw_convention: load        # the cell's sensor reads the tool's weight as +m R^T g
    tare_samples: 50
    filter_kind: butterworth
    cutoff_hz: 30.0             # Hz
    stale_timeout_s: 0.02       # s
    joint_state_timeout_s: 0.05 # s
    tare_on_activate: true
    stamp_source: ros_clock
    sample_trigger: device      # device: one loop pass per sample the device signals; timer: every 1/rate
    autostart: true
    device_segment: facet0
    realtime_priority: 70  # SCHED_FIFO 1-99 when run as its own process; 0 = normal scheduling
