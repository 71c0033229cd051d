"""Control laws of the cell (pure cores, no rclpy)."""
