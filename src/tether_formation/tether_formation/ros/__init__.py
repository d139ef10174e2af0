"""Everything that imports rclpy: the nodes and what they share."""
