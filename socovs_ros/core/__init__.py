"""Pure-numpy core: camera model, pose algebra, interaction matrix, SOCO, IBVS/PBVS, simulator.

Nothing in this package imports rclpy.
"""
