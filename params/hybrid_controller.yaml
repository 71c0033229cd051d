# hybrid_controller: units, ranges and meaning of every key are in facet0_ros/nodes/hybrid_controller.py (SCHEMA).
# Gains = facet0_ros.cell_loop.LoopConfig().controller (tests check it).
hybrid_controller:
  ros__parameters:
    rate_hz: 200.0  # Hz
    stiffness: [2500.0, 2500.0, 2500.0, 120.0, 120.0, 120.0]  # N/m, N·m/rad
    damping_ratio: 1.0
    force_kp: 0.5
    force_ki: 10.0  # 1/s
    force_integral_limit: [20.0, 20.0, 20.0, 2.0, 2.0, 2.0]  # N, N·m
    force_damping: [300.0, 300.0, 300.0, 4.0, 4.0, 4.0]  # N·s/m, N·m·s/rad
    contact_threshold: [2.0, 2.0, 2.0, 0.2, 0.2, 0.2]  # N, N·m
    approach_speed: 0.01  # m/s
    max_position_error: 0.01  # m
    max_orientation_error: 0.1  # rad
    max_wrench: [80.0, 80.0, 80.0, 10.0, 10.0, 10.0]  # N, N·m
    max_torque_step: 1.0  # N·m
    nullspace_stiffness: 10.0  # N·m/rad
    nullspace_damping: 3.0  # N·m·s/rad
    engage_distance: 0.002  # m
    blend_time: 0.1  # s
    wrench_timeout_s: 0.05  # s
    target_timeout_s: 0.5  # s
    joint_state_timeout_s: 0.02  # s
    smoothing_enabled: true
    max_linear_velocity: 0.25  # m/s
    max_linear_acceleration: 2.0  # m/s²
    max_linear_jerk: 40.0  # m/s³
    max_angular_velocity: 1.0  # rad/s
    max_angular_acceleration: 8.0  # rad/s²
    max_angular_jerk: 160.0  # rad/s³
    autostart: true
    realtime_priority: 70  # SCHED_FIFO 1-99 when run as its own process; 0 = normal scheduling
