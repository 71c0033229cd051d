# arm_driver: units, ranges and meaning of every key are in facet0_ros/nodes/arm_driver.py (SCHEMA).
arm_driver:
  ros__parameters:
    rate_hz: 250.0              # Hz, device read and publish rate
    command_timeout_s: 0.05     # s, an older effort command -> zero torque (the arm holds itself)
    stamp_source: ros_clock
    autostart: true
    device_segment: facet0
