# The cell the launcher starts (`facet0 launch`, `facet0 run --mode realtime`): one process per node, in
# this order. cell_sim serves the devices over shared memory; the drivers attach to the segment named
# `device_segment` in their params files. Each executable is the node's console script (setup.cfg).
cell:
  shutdown_timeout_s: 5.0
  nodes:
    - {name: cell_sim, executable: cell_sim, params_file: params/cell_sim.yaml}
    - {name: arm_driver, executable: arm_driver, params_file: params/arm_driver.yaml}
    - {name: ft_driver, executable: ft_driver, params_file: params/ft_driver.yaml}
    - {name: camera_driver, executable: camera_driver, params_file: params/camera_driver.yaml}
    - {name: coarse_policy, executable: coarse_policy, params_file: params/coarse_policy.yaml}
    - {name: refinement_expert, executable: refinement_expert, params_file: params/refinement_expert.yaml}
    - {name: safety_operator, executable: safety_operator, params_file: params/safety_operator.yaml}
    - {name: hybrid_controller, executable: hybrid_controller, params_file: params/hybrid_controller.yaml}
    - {name: task_supervisor, executable: task_supervisor, params_file: params/task_supervisor.yaml}
