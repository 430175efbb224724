"""Thin rclpy nodes of graspseg_ros (installed as the `graspseg_nodes` package)."""
