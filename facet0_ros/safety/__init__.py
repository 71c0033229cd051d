"""The safety operator S_task between policy and controller (pure core, no rclpy)."""
