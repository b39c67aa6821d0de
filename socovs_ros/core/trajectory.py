"""A recorded servo run (simulated or through ROS), the input of the metrics and the plots."""
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np


@dataclass
class Trajectory:
    """Samples k = 0..N-1 of one run; `twists[k]` is the twist commanded after sample k."""

    times: np.ndarray                 # (N,) seconds from the start
    camera_poses: np.ndarray          # (N, 4, 4) true T_target_camera
    features_px: np.ndarray           # (N, n, 2) true projections of the target points (pixels)
    twists: np.ndarray                # (N, 6) [v, ω] camera frame, m/s and rad/s
    desired_features_px: np.ndarray   # (n, 2)
    desired_pose: np.ndarray          # 4x4 T_target_camera*
    target_points: np.ndarray         # (n, 3) metres, target frame
    image_size: Tuple[int, int]       # (width, height) of the true image
    image_bounds: Optional[Tuple[float, float, float, float]] = None  # (u_min, v_min, u_max, v_max)
