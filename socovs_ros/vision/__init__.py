"""Pure vision front end: dot-target rendering, tracking and pose estimation (OpenCV, no rclpy)."""
