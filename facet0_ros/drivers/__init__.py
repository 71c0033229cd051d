"""Device drivers of the cell: pure processing cores and their thin rclpy nodes."""
