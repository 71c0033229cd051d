# ft_driver: generated from the declarations in facet0_ros/config/ft_driver.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
ft_driver:
  ros__parameters:
    sample_rate_hz: 200.0  # [Hz] the device sample rate (the loop rate when sample_trigger is timer); the low-pass filter is designed for it
    tool_mass: 0.86  # [kg] mass distal of the sensor (hand, fingers), removed as m R^T g
    tool_com: [-0.00849, 0.0, 0.04726]  # [m] tool centre of mass in the sensor frame
    gravity: [0.0, 0.0, -9.81]  # [m/s²] gravity in the base frame
    raw_convention: load  # sign of the raw reading: 'load' (tool on sensor: a free tool reads its weight, as this cell's sensor does) or 'support' (sensor on tool) {support, load}
    tare_samples: 20  # [samples] valid samples a tare averages into the bias (0.1 s at 200 Hz)
    filter_kind: butterworth  # low-pass filter {first_order, butterworth, none}
    cutoff_hz: 30.0  # [Hz] low-pass cutoff, below sample_rate_hz / 2
    stale_timeout_s: 0.0125  # [s] a raw sample older than this (device clock) is invalid: 2.5 periods at 200 Hz
    stream_timeout_s: 0.05  # [s] no new usable sample (fresh, finite, not saturated) for this long once the stream has started: /diagnostics ERROR (live)
    joint_state_timeout_s: 0.05  # [s] sensor orientation from /joint_states older than this is not used (live)
    tare_on_activate: true  # start a tare on activation (hold the tool free of contact)
    stamp_source: ros_clock  # header stamps from the node's clock (sim time under use_sim_time) or the device's sample time {ros_clock, device} (live)
    sample_trigger: device  # device: run the loop when the device signals a new sample (shared-memory devices), falling back to the rate_hz timer for a device that cannot signal; timer: always the timer {device, timer}
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
    device_backend: shm  # when run as its own process: the device backend, by name (entry-point group facet0.device_backends; shm: the MuJoCo cell's shared memory). A real robot is one more registered backend and this parameter
    device_segment: facet0  # when run as its own process: the address the device backend attaches to (for shm, the shared-memory segment cell_sim serves)
    device_attach_timeout_s: 60.0  # [s] when run as its own process: how long to keep trying to attach to the device segment (cell_sim creates it; on a cold machine that takes seconds) before failing start-up
    realtime_priority: 70  # when run as its own process: 1-99 runs it (and the middleware threads it starts) under SCHED_FIFO at this priority, ahead of every ordinary process; 0 keeps the normal scheduler
