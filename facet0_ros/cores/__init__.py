"""Each node's pure core (no rclpy): what its node module wraps and the plain-Python loop drives."""
