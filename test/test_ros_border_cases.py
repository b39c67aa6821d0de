"""Cases 2, 4 and 6 through ROS: the image paths near the border, with the demo's settings.

The three nodes run as separate processes on a private ROS_DOMAIN_ID (the `loop` fixture of
test/conftest.py, leased by NodeProcesses as socovs-demo does), with config/mock_demo.yaml as `make
demo` uses it (τ = 2 s at 30 Hz). The recorded true camera poses give the true image points of the
whole run: SOCO must converge and keep every point inside the case's image bounds (Case 6, without
bounds: inside the image, with room for a whole dot).
"""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.metrics import past_bounds_px, trajectory_metrics
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate
from socovs_ros.tools.time_to_goal import file_settings

CONFIG = Path(__file__).resolve().parents[1] / 'config'
CASE4 = CONFIG / 'cases' / 'case4_rot180_border.yaml'

SERVO_TIMEOUT_S = 40.0
#: The robot still moves on the previous twist while an image travels: robust SOCO's visibility
#: constraint holds over the measured age of the answered features plus uncertainty_latency_s (20 ms in
#: config/mock_demo.yaml). Measured on a loaded 2-core VM: Case 4 with the timer 0.24 px past the bounds
#: (without latency compensation 0.4 to 4.8 px, by the timer's phase). The band allows for the tracker's
#: sub-pixel error and scheduling beyond the 20 ms.
BOUNDS_TOLERANCE_PX = 1.0
#: Case 6 has no bounds: its image path must stay this far inside the image (its dots are 20-21 px).
CASE6_MARGIN_PX = 15.0


@pytest.mark.parametrize('case', ['case2_rot90_border', 'case4_rot180_border', 'case6_noncoplanar'])
def test_soco_converges_through_ros_with_the_points_inside_the_bounds(case, loop):
    run = loop(case, 'soco', fast=False)
    status, reason = run.servo(SERVO_TIMEOUT_S)
    assert status == 'converged', reason
    run.recorder.spin(0.2)
    trajectory, scenario = run.trajectory(), run.scenario
    metrics = trajectory_metrics(trajectory)
    assert metrics['final_feature_error_px'] < 2 * scenario.convergence.feature_px
    assert metrics['final_position_error_m'] < 2 * scenario.convergence.position_m
    points = trajectory.features_px                    # (samples, n, 2) true projections
    assert len(points) > 100                           # the whole run, sampled at the camera rate
    if scenario.image_bounds is None:
        width, height = trajectory.image_size
        inner = (CASE6_MARGIN_PX, CASE6_MARGIN_PX, width - CASE6_MARGIN_PX, height - CASE6_MARGIN_PX)
        outside = past_bounds_px(points, inner)
    else:
        outside = past_bounds_px(points, scenario.image_bounds) - BOUNDS_TOLERANCE_PX
    assert outside <= 0, f'a point went {outside:.2f} px beyond the allowed band'


def _past_bounds(run) -> float:
    return past_bounds_px(run.trajectory().features_px, run.scenario.image_bounds)


def test_latency_compensation_keeps_case4_inside_the_bounds_with_the_timer(loop):
    # the timer answers each image up to one period late: the measured age enters (3.22)
    run = loop('case4_rot180_border', 'soco', {'tick_on_features': False}, fast=False)
    status, reason = run.servo(SERVO_TIMEOUT_S)
    assert status == 'converged', reason
    run.recorder.spin(0.2)
    robust = _past_bounds(run)
    assert robust <= BOUNDS_TOLERANCE_PX, f'robust SOCO: {robust:.2f} px past the bounds'
    ages = [float(v['twist_stamp']) - float(v['features_stamp'])
            for _, state, v in run.recorder.statuses if state == 'servoing']
    print(f'\nrobust SOCO with the timer: {robust:.2f} px past the bounds; the answered images were '
          f'{1e3 * np.median(ages):.1f} ms old (median), {1e3 * max(ages):.1f} ms at most')
    # without the compensation, a latency of one period passes the bounds: the simulator's true latency,
    # at the demo's settings (deterministic; the same ROS run without it depends on the timer's phase
    # against the camera's: measured 0.4 to 4.8 px past)
    demo = file_settings(CONFIG / 'mock_demo.yaml') + ['controller.uncertainty_latency_s=0.0']
    period = load_scenario(CASE4, demo).dt
    nominal = simulate(load_scenario(CASE4, demo + [f'latency_s={period}']))
    assert nominal.metrics['min_bounds_margin_px'] < -BOUNDS_TOLERANCE_PX, nominal.metrics
