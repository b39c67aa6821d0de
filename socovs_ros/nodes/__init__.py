"""Thin ROS 2 nodes: translate messages and parameters to core and vision calls."""
