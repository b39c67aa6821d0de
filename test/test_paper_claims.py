"""The paper's simulation claims (section 5), measured on the shipped cases in closed loop.

Each run goes through the same path as socovs-sim and socovs-compare (OpenCV pose estimation of the
simulated image points). docs/reproduction.md lists the same claims with the measured numbers.
"""
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
SIMULATION_CASES = ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
                    'case5_ibvs_local_minimum', 'case6_noncoplanar', 'case7_noisy_miscalibrated',
                    'case8_noisy_translation')


@lru_cache(maxsize=None)
def run(case: str, method: str, alpha=None, error_reduction_rate=None):
    """One closed-loop run, cached across the tests of this module."""
    scenario = load_scenario(CASES / f'{case}.yaml')
    changes = {k: v for k, v in (('alpha', alpha), ('error_reduction_rate', error_reduction_rate))
               if v is not None}
    if changes:
        scenario = replace(scenario, controller=scenario.controller.replace(**changes))
    return simulate(scenario, method)


@pytest.mark.parametrize('case', SIMULATION_CASES)
def test_soco_converges_in_every_case(case):
    result = run(case, 'soco')
    assert result.status == 'converged', result.reason
    # judged on the true, noise-free state; Cases 7-8 with thresholds sized to their +-2 px noise
    scenario = load_scenario(CASES / f'{case}.yaml')
    assert result.metrics['final_feature_error_px'] <= scenario.convergence.feature_px
    assert result.metrics['final_position_error_m'] <= scenario.convergence.position_m


def test_ibvs_fails_the_180_degree_rotation_by_retreating():
    result = run('case3_rot180', 'ibvs')
    assert result.status != 'converged'
    assert result.metrics['max_retreat_m'] > 1.0  # Chaumette's conundrum: the camera backs away


@pytest.mark.parametrize('case', ('case2_rot90_border', 'case4_rot180_border'))
def test_pbvs_loses_the_points_near_the_border(case):
    result = run(case, 'pbvs')
    assert result.status == 'features_lost'
    assert result.metrics['min_image_margin_px'] < 0.0


@pytest.mark.parametrize('case', ('case2_rot90_border', 'case4_rot180_border'))
def test_soco_keeps_every_point_inside_the_bounds(case):
    result = run(case, 'soco')
    assert result.status == 'converged', result.reason
    assert result.metrics['visibility_violated'] is False
    u_min, v_min, u_max, v_max = result.trajectory.image_bounds
    points = result.trajectory.features_px
    assert points[..., 0].min() >= u_min and points[..., 0].max() <= u_max
    assert points[..., 1].min() >= v_min and points[..., 1].max() <= v_max


def test_case1_soco_camera_path_like_pbvs_and_image_paths_like_ibvs():
    soco, ibvs, pbvs = (run('case1_general', m).metrics for m in ('soco', 'ibvs', 'pbvs'))
    assert pbvs['camera_path_m'] < 0.7 * ibvs['camera_path_m']  # the case tells the two apart
    assert ibvs['feature_path_px_mean'] < 0.9 * pbvs['feature_path_px_mean']
    assert soco['camera_path_m'] == pytest.approx(pbvs['camera_path_m'], rel=0.05)
    assert soco['feature_path_px_mean'] == pytest.approx(ibvs['feature_path_px_mean'], rel=0.05)


def test_growing_alpha_moves_soco_from_ibvs_like_to_pbvs_like():
    """Figs. 2-3 with the paper's α values times f (our τ_s is in pixels, see docs/reproduction.md)."""
    alphas = (10.0, 100.0, 1000.0, 10000.0)
    results = [run('case1_general', 'soco', alpha=a) for a in alphas]
    assert all(r.status == 'converged' for r in results)
    camera = np.array([r.metrics['camera_path_m'] for r in results])
    image = np.array([r.metrics['feature_path_px_mean'] for r in results])
    assert np.all(np.diff(camera) <= 0.01 * camera[:-1]) and camera[0] > 1.3 * camera[-1]
    assert np.all(np.diff(image) >= -0.01 * image[:-1]) and image[-1] > 1.1 * image[0]
    ibvs, pbvs = run('case1_general', 'ibvs').metrics, run('case1_general', 'pbvs').metrics
    assert image[0] == pytest.approx(ibvs['feature_path_px_mean'], rel=0.05)
    assert camera[-1] == pytest.approx(pbvs['camera_path_m'], rel=0.05)


def test_smaller_lambda_converges_in_fewer_ticks():
    slow, fast = run('case1_general', 'soco'), run('case1_general', 'soco', error_reduction_rate=0.95)
    assert slow.status == fast.status == 'converged'
    assert fast.steps < 0.5 * slow.steps


def test_case5_ibvs_stalls_in_a_local_minimum_that_soco_avoids():
    ibvs = run('case5_ibvs_local_minimum', 'ibvs')
    assert ibvs.status == 'max_steps'
    assert np.linalg.norm(ibvs.trajectory.twists[-2]) < 1e-9      # zero velocity ...
    assert ibvs.metrics['final_feature_error_px'] > 10.0         # ... with image error left
    assert run('case5_ibvs_local_minimum', 'pbvs').status == 'features_lost'
    assert run('case5_ibvs_local_minimum', 'soco').status == 'converged'
