# viewer: generated from the declarations in facet0_ros/config/viewer.py; do not edit by hand,
# run `facet0 params generate` after changing a declaration (a test checks this file equals them).
viewer:
  ros__parameters:
    host: 127.0.0.1  # address the Foxglove WebSocket server binds to; anything but 127.0.0.1 lets whoever reaches the port see the cell (the viewer warns)
    port: 8765  # TCP port of the WebSocket server (0: any free port; the Foxglove app's default is 8765)
    camera_rate_hz: 5.0  # [Hz] rate at which each camera's images and camera info are served (timers on the cell's clock; the cameras publish 15 Hz)
    task: ram  # the task whose fixture the 3-D scene shows (facet0 run and launch pass theirs) {ram, cpu, disk, gpu, lever}
    scene: true  # serve the transform tree and the 3-D scene (/tf, /tf_static, /viewer/scene, /viewer/plan, /viewer/force)
