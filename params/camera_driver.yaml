# camera_driver: generated from the declarations in facet0_ros/config/camera_driver.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
camera_driver:
  ros__parameters:
    rate_hz: 15.0  # [Hz] frame-set read and publish rate (the data timeline is 15 Hz)
    fovy_deg: 45.0  # [deg] vertical field of view of the pinhole model used for a view whose device reports no intrinsics
    stamp_source: ros_clock  # header stamps from the node's clock (sim time under use_sim_time) or the device's sample time {ros_clock, device} (live)
    sample_trigger: device  # device: run the loop when the device signals a new sample (shared-memory devices), falling back to the rate_hz timer for a device that cannot signal; timer: always the timer {device, timer}
    autostart: true  # configure and activate at start-up (no lifecycle manager needed)
    device_backend: shm  # when run as its own process: the device backend, by name (entry-point group facet0.device_backends; shm: the MuJoCo cell's shared memory). A real robot is one more registered backend and this parameter
    device_segment: facet0  # when run as its own process: the address the device backend attaches to (for shm, the shared-memory segment cell_sim serves)
    device_attach_timeout_s: 60.0  # [s] when run as its own process: how long to keep trying to attach to the device segment (cell_sim creates it; on a cold machine that takes seconds) before failing start-up
