"""The ROS 2 runtime of the cell: node cores (control and safety laws) and their rclpy wrappers, CLI."""
