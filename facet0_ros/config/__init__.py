"""Every node's parameters, declared once: one frozen dataclass per node whose fields are its parameters.

Each module here holds one node's config (no rclpy): the node derives its ROS parameter schema from
it, ``params/<node>.yaml`` is generated from it, and the plain-Python loop, lockstep and the
realtime processes all build it from those same files (:mod:`facet0_ros.config.cell`).
"""
