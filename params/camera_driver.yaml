# camera_driver: units, ranges and meaning of every key are in facet0_ros/nodes/camera_driver.py (SCHEMA).
camera_driver:
  ros__parameters:
    rate_hz: 15.0               # Hz, the data timeline
    fovy_deg: 45.0              # deg, only for a view whose device reports no intrinsics
    stamp_source: ros_clock
    sample_trigger: device      # device: one loop pass per sample the device signals; timer: every 1/rate
    autostart: true
    device_segment: facet0
