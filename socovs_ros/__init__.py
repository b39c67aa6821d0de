"""socovs_ros: SOCO visual servoing.

`core` and `vision` are pure numpy/OpenCV; `nodes` wrap them for ROS 2.
"""
