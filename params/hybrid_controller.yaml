# hybrid_controller: generated from the declarations in facet0_ros/config/hybrid_controller.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
hybrid_controller:
  ros__parameters:
    rate_hz: 200.0  # [Hz] control rate; the controller's period and the interpolator's step are 1 / rate_hz
    stiffness: [2500.0, 2500.0, 2500.0, 120.0, 120.0, 120.0]  # [N/m, N·m/rad] impedance K on position axes: W = K e + D (v_d - v), task frame [x y z rx ry rz]
    damping_ratio: 1.0  # zeta: D_i = 2 zeta sqrt(K_i Lambda_ii) (live)
    force_kp: 0.5  # force axes: W = F_d + kp (F_d - F) + ki ∫(F_d - F) dt - D_f v (live)
    force_ki: 10.0  # [1/s] integral gain of the force law (live)
    force_integral_limit: [20.0, 20.0, 20.0, 2.0, 2.0, 2.0]  # [N, N·m] anti-windup clamp on |ki ∫(F_d - F) dt| per axis
    force_damping: [300.0, 300.0, 300.0, 4.0, 4.0, 4.0]  # [N·s/m, N·m·s/rad] D_f on force axes
    contact_threshold: [2.0, 2.0, 2.0, 0.2, 0.2, 0.2]  # [N, N·m] a force axis is in contact once the applied wrench along F_d reaches min(this, |F_d|/2)
    approach_speed: 0.01  # [m/s] a force axis not yet in contact drives at most D_f (approach_speed - v) (live)
    max_position_error: 0.01  # [m] clip on the position error fed to the impedance
    max_orientation_error: 0.1  # [rad] clip on the orientation error fed to the impedance
    max_wrench: [80.0, 80.0, 80.0, 10.0, 10.0, 10.0]  # [N, N·m] per-axis clip on the commanded task-frame wrench
    max_torque_step: 1.0  # [N·m] the most a joint torque changes per period
    nullspace_stiffness: 10.0  # [N·m/rad] tau_0 = k_ns (q_nominal - q) - d_ns dq, projected into the null space (live)
    nullspace_damping: 3.0  # [N·m·s/rad] d_ns of the null-space law (live)
    engage_distance: 0.002  # [m] a force axis engages when its target is this far ahead of the tool, retracts when behind (live)
    reapproach_time: 0.5  # [s] for this long after a missing wrench is back, a force axis not in contact approaches along F_d at most approach_speed until it engages; then the limit rises at 0.5 m/s² (live)
    blend_time: 0.1  # [s] the wrench blends from the old to the new mode over this time at a switch (live)
    wrench_timeout_s: 0.05  # [s] a wrench older than this is missing: force axes hold position
    target_timeout_s: 0.5  # [s] no safety target for this long: flagged stale; the last safe target holds (live)
    joint_state_timeout_s: 0.02  # [s] joint states older than this: no command (the arm driver times out to zero torque) (live)
    smoothing_enabled: true  # jerk-limited interpolation between targets
    max_linear_velocity: 0.25  # [m/s] interpolator limit per base axis
    max_linear_acceleration: 2.0  # [m/s²] interpolator limit
    max_linear_jerk: 40.0  # [m/s³] interpolator limit
    max_angular_velocity: 1.0  # [rad/s] interpolator limit per rotation-vector component
    max_angular_acceleration: 8.0  # [rad/s²] interpolator limit
    max_angular_jerk: 160.0  # [rad/s³] interpolator limit
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
    realtime_priority: 70  # when run as its own process: 1-99 runs it (and the middleware threads it starts) under SCHED_FIFO at this priority, ahead of every ordinary process; 0 keeps the normal scheduler
