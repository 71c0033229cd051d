# The cell the launcher starts: one process per node, in this order. The drivers attach the devices
# that the sim node serves over shared memory (segment `device_segment` in each params file).
cell:
  shutdown_timeout_s: 5.0
  nodes:
    - {name: arm_driver, executable: arm_driver, params_file: params/arm_driver.yaml}
    - {name: ft_driver, executable: ft_driver, params_file: params/ft_driver.yaml}
    - {name: camera_driver, executable: camera_driver, params_file: params/camera_driver.yaml}
