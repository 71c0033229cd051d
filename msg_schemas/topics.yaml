# The topic contract of Facet-0 Cell: every topic, its standard ROS 2 type, rate, QoS, frame, units
# and, where a standard type carries a structured payload, the field layout. Nodes build their
# publishers and subscriptions from this file, so a name or a type lives here only.
version: 1

frames:
  base: base_link        # robot base = world; z up
  tcp: tcp               # tool centre point between the fingertips
  ft: ft_sensor          # F/T sensor frame, z out of the flange
  # Ground-truth frames of the sim (viewer and bags only: facet0_ros/viewer/frames.py)
  chassis: chassis       # the chassis origin (top surface centre), from /sim/task_frames
  slot: slot             # the slot entrance (z into the slot), from /sim/expert_view
  part: part             # the part's body frame, from /sim/expert_view
  subgoal: subgoal_frame # the task frame of the sub-goal in force (/task/subgoal's task_frame)

# The action–wrench chunk: H rows of [x y z rx ry rz gripper | fx fy fz tx ty tz], one row per
# 1/15 s on the data timeline. Carried as trajectory_msgs/JointTrajectory: joint_names = columns,
# points[i].positions = row i, points[i].time_from_start = i * row_period_s.
chunk_layout:
  columns: [x, y, z, rx, ry, rz, gripper, fx, fy, fz, tx, ty, tz]
  executable_columns: 7  # only the first seven are ever executed
  horizon: 50
  row_period_s: 0.0666666667
  units: {x: m, y: m, z: m, rx: rad, ry: rad, rz: rad, gripper: "opening fraction [0 closed, 1 open]",
          fx: N, fy: N, fz: N, tx: N·m, ty: N·m, tz: N·m}
  frame: base_link       # positions and rotation vectors of the TCP in the base frame; wrench in the tool frame

qos_profiles:
  sensor:  {reliability: reliable, durability: volatile, history: keep_last, depth: 10}
  image:   {reliability: reliable, durability: volatile, history: keep_last, depth: 5}
  command: {reliability: reliable, durability: volatile, history: keep_last, depth: 1}
  event:   {reliability: reliable, durability: volatile, history: keep_last, depth: 100}
  latched: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}

topics:
  - name: /clock
    type: rosgraph_msgs/msg/Clock
    rate_hz: 200
    qos: sensor
    publisher: cell_sim
    description: sim time, lockstep mode only (advanced once per controller tick)
  - name: /joint_states
    type: sensor_msgs/msg/JointState
    rate_hz: 200
    qos: sensor
    publisher: arm_driver
    units: {position: rad, velocity: rad/s, effort: N·m}
    layout: {name: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]}
  - name: /arm/ee_pose
    type: geometry_msgs/msg/PoseStamped
    rate_hz: 200
    qos: sensor
    publisher: arm_driver
    frame: base_link
    units: {position: m}
    description: TCP pose by Pinocchio forward kinematics of /joint_states
  - name: /gripper/state
    type: sensor_msgs/msg/JointState
    rate_hz: 200
    qos: sensor
    publisher: arm_driver
    units: {position: m, velocity: m/s, effort: "1 while grasping, else 0"}
    layout: {name: [gripper_width]}
  - name: /arm/effort_command
    type: std_msgs/msg/Float64MultiArray
    rate_hz: 200
    qos: command
    publisher: hybrid_controller
    units: {data: N·m}
    layout: {data: "(7,) joint torques on top of the arm's gravity compensation", length: 7}
  - name: /gripper/command
    type: std_msgs/msg/Float64
    rate_hz: 200
    qos: command
    publisher: hybrid_controller
    units: {data: "opening fraction [0 closed, 1 open]"}
  - name: /ft/wrench
    type: geometry_msgs/msg/WrenchStamped
    rate_hz: 200
    qos: sensor
    publisher: ft_driver
    frame: ft_sensor
    units: {force: N, torque: N·m}
    description: tared, tool-gravity compensated, low-pass filtered; the wrench the environment applies to the tool
  - name: /camera/scene_left/image_raw
    type: sensor_msgs/msg/Image
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: scene_left_optical
    layout: {encoding: rgb8}
  - name: /camera/scene_left/camera_info
    type: sensor_msgs/msg/CameraInfo
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: scene_left_optical
  - name: /camera/scene_right/image_raw
    type: sensor_msgs/msg/Image
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: scene_right_optical
    layout: {encoding: rgb8}
  - name: /camera/scene_right/camera_info
    type: sensor_msgs/msg/CameraInfo
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: scene_right_optical
  - name: /camera/wrist/image_raw
    type: sensor_msgs/msg/Image
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: wrist_optical
    layout: {encoding: rgb8}
  - name: /camera/wrist/camera_info
    type: sensor_msgs/msg/CameraInfo
    rate_hz: 15
    qos: image
    publisher: camera_driver
    frame: wrist_optical
  - name: /policy/coarse_chunk
    type: trajectory_msgs/msg/JointTrajectory
    rate_hz: 10
    qos: command
    publisher: coarse_policy
    frame: base_link
    layout: chunk_layout
  - name: /policy/refined_chunk
    type: trajectory_msgs/msg/JointTrajectory
    rate_hz: 20
    qos: command
    publisher: refinement_expert
    frame: base_link
    layout: chunk_layout
  - name: /safety/target
    type: trajectory_msgs/msg/JointTrajectory
    rate_hz: 20
    qos: command
    publisher: safety_operator
    frame: base_link
    layout: {joint_names: [x, y, z, rx, ry, rz, gripper], points: "one point: the applied 7-D target"}
    description: the only target the controller accepts
  - name: /safety/events
    type: diagnostic_msgs/msg/DiagnosticArray
    rate_hz: 0   # event-driven
    qos: event
    publisher: safety_operator
    layout: {status: "one DiagnosticStatus per intervention: name = event kind, values = field, requested, applied"}
  - name: /safety/stop_state
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0   # on each change, and once when safety_operator is configured
    qos: latched
    publisher: safety_operator
    layout:
      name: protective_stop
      level: "ERROR (2) while stopped, OK (0) while released"
      message: "reason of the last change: requested on /safety/stop | ft_fault: /ft/wrench missing ... | reset on /safety/reset | configured"
      hardware_id: safety_operator
      values: [stopped, since_s, stops, cause]
      encoding: "stopped true/false; since_s the safety operator's clock (s, sim time under use_sim_time) at the last change, float repr; stops the count of stops raised since configure; cause requested (on /safety/stop) | ft_fault (the F/T wrench missing past ft_loss_stop_s on a contact-critical sub-goal)"
    description: the protective stop in force (codec StopState in msg_schemas/wire/safety.py); hybrid_controller holds the measured pose while stopped is true and ignores /safety/target until it turns false
  - name: /task/instruction
    type: std_msgs/msg/String
    rate_hz: 0
    qos: latched
    publisher: task_supervisor
  - name: /task/subgoal
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0
    qos: latched
    publisher: task_supervisor
    layout:
      name: verb
      message: instruction
      hardware_id: task
      values: [trial, index, verb, contact_critical, force_axes, force_setpoint, f_max, task_frame, task_frame_rotation]
      encoding: "floats as Python repr (exact); force_axes comma-separated (empty: none); force_setpoint 6 numbers (N, N·m, the wrench the tool applies, task frame); task_frame_rotation the task frame's R (3, 3) in base_link, 9 numbers row-major, filled per trial from /sim/task_frames; bools true/false"
    description: the sub-goal in force; hybrid_controller builds its ControlMode from it, cell_sim judges it (codec SubgoalCommand in msg_schemas/wire/task.py)
  - name: /task/judge
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 15
    qos: sensor
    publisher: cell_sim
    layout:
      name: judge
      hardware_id: task
      values: [subgoal_index, subgoal_complete, phase, contact, wrench_norm, off_axis_force, violation, reset_id, time_s,
               subgoal_duration_s, subgoal_peak_force, subgoal_peak_off_axis_force, subgoal_violation,
               success, trial_violation, subgoals_completed, peak_force, peak_off_axis_force, placement_error_mm, cycle_time_s]
      encoding: "floats as Python repr; bools true/false; wrench_norm, off_axis_force and peaks in N; time_s and durations s of sim time since the cell's reset; reset_id = the cell's reset counter; subgoal_* over the sub-goal in force; the rest are the trial's metrics so far (facet0_sim.judge.TrialResult)"
    description: the judge's per-step verdict from privileged sim state; also published at once on the step a sub-goal completes
  - name: /task/trial
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0
    qos: event
    publisher: task_supervisor
    layout:
      name: "start | stop | result"
      values: [task, trial, seed, success, violation, peak_off_axis_force, placement_error_mm, cycle_time_s,
               reason, subgoals_completed, peak_force, duration_s, "subgoal.<i>.{verb, completed, duration_s, peak_force, peak_off_axis_force, violation}"]
      encoding: "start: task, trial, seed; stop: + reason (complete | timeout | aborted); result: all values"
  - name: /demo/perturbation
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0   # once when a perturbation window starts; only in recovery demonstrations
    qos: event
    publisher: demos
    layout:
      name: perturbation
      message: the verb of the sub-goal in force when it started
      hardware_id: demos
      values: [start_s, end_s, offset, subgoal_index]
      encoding: "start_s, end_s the cell's clock (s, the clock of every stamp and log time; a target applied at t with start_s <= t < end_s is perturbed), float repr; offset six floats x y z (m) rx ry rz (rad) added to each target before the safety operator bounds it"
    description: a recovery demonstration's perturbation window (codec Perturbation in msg_schemas/wire/demo.py, written by facet0 demos record --perturb); the dataset masks the perturbed rows out of the action target and keeps the recovery
  - name: /demo/intervention
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0   # once when the supervisor hands back (or the trial ends under it); only in rollouts with --intervene
    qos: event
    publisher: rollouts
    layout:
      name: intervention
      message: the verb of the sub-goal in force when the supervisor took over
      hardware_id: rollouts
      values: [start_s, end_s, subgoal_index, reason]
      encoding: "start_s, end_s the cell's clock (s; a target applied at t with start_s <= t < end_s is the supervisor's), float repr; reason: stalled | off_axis_force | lateral_error (the envelope the rollout left)"
    description: a policy rollout's intervention, the supervisor (the scripted expert standing in for a person) driving the arm (codec Intervention in msg_schemas/wire/demo.py, written by facet0 rollouts collect --intervene; the envelope in facet0_ros/demos/intervention.py)
  - name: /sim/expert_view
    type: std_msgs/msg/Float64MultiArray
    rate_hz: 20
    qos: sensor
    publisher: cell_sim
    frame: base_link
    units: {stamp: s, position: m, rotation: "matrix entries, row-major", flags: "1.0 true / 0.0 false"}
    layout:
      encoding: "layout.dim[i] = one field in this order: label = field, size = item count, stride = float64 values per item; data_offset 0; a pose = p (3,) then R (3, 3) row-major"
      dim: [stamp (1 x 1), part_pose (1 x 12), part_held (1 x 1), part_goal_pose (1 x 12), slot_frame (1 x 12), press_points (N_press x 12), latches_clicked (N_latch x 1)]
    description: "privileged teleoperator view (codec ExpertView in msg_schemas/wire/expert.py), read only by a privileged backend (BackendEntry.privileged): the scripted expert, and the privileged learned state student (flow-state, --policy state, reported as [privileged]: an upper bound, never the default); a real cell's pose estimator would publish it. No other learned policy reads it"
  - name: /sim/task_frames
    type: diagnostic_msgs/msg/DiagnosticStatus
    rate_hz: 0
    qos: latched
    publisher: cell_sim
    frame: base_link
    layout:
      name: task_frames
      hardware_id: task
      values: [task, reset_id, seed, "frame.<name>: p (3,) m then R (3, 3) row-major, 12 numbers"]
    description: the trial's task frames (world, every sub-goal's task_frame, and chassis, the chassis origin), published at each reset; the supervisor fills task_frame_rotation from it
  - name: /diagnostics
    type: diagnostic_msgs/msg/DiagnosticArray
    rate_hz: 1
    qos: event
    publisher: every node
    layout: {status: "one per node: rate_hz, deadline_misses, input_staleness_s"}

# Bag-only topics: derived from the topics above (facet0_ros/viewer/scene_topics.py) and written into bags by the
# recorder and served by the viewer, never published over DDS: tf2_msgs has no Python type in the ROS wheels, and
# a lockstep cell is isolated anyway (docs/bags.md, "Frames and scene").
bag_topics:
  - name: /tf
    type: tf2_msgs/msg/TFMessage
    rate_hz: 220   # one per /joint_states (200 Hz) and one per /sim/expert_view (20 Hz)
    qos: sensor
    publisher: viewer
    frame: base_link
    description: "the arm's links from /joint_states by Pinocchio (base_link -> link1 .. link7 -> hand -> fingers); slot and part from /sim/expert_view"
  - name: /tf_static
    type: tf2_msgs/msg/TFMessage
    rate_hz: 0     # at the first joint state, at each reset and at each change of sub-goal frame
    qos: latched
    publisher: viewer
    frame: base_link
    description: "hand -> tcp, ft_sensor, wrist_optical; base_link -> scene_left_optical, scene_right_optical, chassis (/sim/task_frames), subgoal_frame (the task frame of /task/subgoal)"
  - name: /viewer/scene
    type: visualization_msgs/msg/MarkerArray
    rate_hz: 1
    qos: latched
    publisher: viewer
    layout: {markers: "namespace cell: one marker per geom MuJoCo simulates (a capsule: a cylinder and two spheres), frame-locked to its link, chassis, part or base_link"}
  - name: /viewer/plan
    type: visualization_msgs/msg/MarkerArray
    rate_hz: 20    # one per /policy/refined_chunk
    qos: sensor
    publisher: viewer
    frame: base_link
    layout: {markers: "line strips: proposed = the refined chunk's TCP positions; safety_targets = the last 60 /safety/target positions"}
  - name: /viewer/force
    type: std_msgs/msg/Float64MultiArray
    rate_hz: 15    # one per /task/judge
    qos: sensor
    publisher: viewer
    units: {data: N}
    layout: {dim: [contact_force (1 x 1), f_max (1 x 1), ft_force (1 x 1)], encoding: "the judge's contact force (/task/judge wrench_norm), the F_max of the sub-goal in force (/task/subgoal f_max), |force| of the latest /ft/wrench; numbers a plot panel draws (the contract carries the first two as text)"}

services:
  - {name: /ft_driver/tare, type: std_srvs/srv/Trigger, server: ft_driver}
  - {name: /task_supervisor/start_trial, type: std_srvs/srv/Trigger, server: task_supervisor}
  - {name: /task_supervisor/abort_trial, type: std_srvs/srv/Trigger, server: task_supervisor}
  - name: /safety/stop
    type: std_srvs/srv/Trigger
    server: safety_operator
    layout:
      response.message: "stopped (stop N): N the stop's count; a stop while stopped succeeds and says already stopped"
    description: protective stop, latched until /safety/reset; served whether or not safety_operator is active, once configured
  - name: /safety/reset
    type: std_srvs/srv/Trigger
    server: safety_operator
    layout:
      response.message: "released | not stopped (success true either way)"
    description: clears the protective stop; the next chunk is stepped from the measured state
  - name: /cell_sim/reset_trial
    type: std_srvs/srv/Trigger
    server: cell_sim
    layout:
      response.message: "reset_id=K seed=S: K the cell's new reset counter (the reset_id of the /sim/task_frames it publishes), S the reset's seed; both integers"
    description: resets the cell for a trial (codec ResetReply in msg_schemas/wire/task.py)
