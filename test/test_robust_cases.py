"""Robust SOCO closed loops (issue #9): the border cases 2 and 4 miscalibrated, noisy and late; the
simulated loop's latency.

The simulator projects with the TRUE camera, so `visibility_violated` and `min_image_margin_px` are the
true image points. Robust SOCO must converge with every true point inside the 10..500 px bounds; nominal
SOCO, on the same runs, must not (it loses a point or passes a bound): side by side in docs/robustness.md.
"""
import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import integrate_twist
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

#: robust SOCO's model bounds (controller parameters); + LATENCY when the controller is told the latency
MODEL = ['controller.uncertainty_focal_rel=0.1', 'controller.uncertainty_principal_px=20.0',
         'controller.uncertainty_depth_rel=0.2', 'controller.uncertainty_noise_px=1.0']
LATENCY = ['controller.uncertainty_latency_s=0.1']
#: the errors of the true loop (scenario overrides); 'latency' also tells the controller the latency
CONDITIONS = {
    'miscalibrated': ['controller_camera={fx: 900, fy: 1100, cx: 240, cy: 266}'],
    'miscalibrated, other corner': ['controller_camera={fx: 1100, fy: 900, cx: 272, cy: 240}'],
    'noise 1 px': ['noise_px=1.0'],
    'latency 0.1 s': ['latency_s=0.1'],
}
CASES = ('case2_rot90_border', 'case4_rot180_border')


def run(case, condition, robust):
    overrides = list(CONDITIONS[condition])
    if robust:
        overrides += MODEL + (LATENCY if 'latency' in condition else [])
    return simulate(load_scenario(f'config/cases/{case}.yaml', overrides)).metrics


@pytest.mark.parametrize('case', CASES)
@pytest.mark.parametrize('condition', list(CONDITIONS))
def test_robust_soco_converges_inside_the_bounds_where_nominal_soco_does_not(case, condition):
    robust, nominal = run(case, condition, True), run(case, condition, False)
    print(f'{case}, {condition}: robust {robust["status"]} margin {robust["min_image_margin_px"]:.2f} px '
          f'in {robust["steps"]} ticks; nominal {nominal["status"]} '
          f'margin {nominal["min_image_margin_px"]:.2f} px')
    assert robust['status'] == 'converged' and robust['visibility_violated'] is False
    assert robust['min_image_margin_px'] >= 10.0
    assert nominal['status'] != 'converged' or nominal['visibility_violated']


def test_robust_soco_converges_with_every_error_at_once():
    # thresholds sized to the ±1 px noise, as in case 7 (the true state's jitter at the noise floor is
    # about 0.6 px with the miscalibration and the latency)
    overrides = CONDITIONS['miscalibrated'] + [
        'noise_px=1.0', 'latency_s=0.1', *MODEL, *LATENCY, 'controller.converged_feature_px=1.0',
        'controller.converged_position_m=0.002', 'controller.converged_rotation_deg=0.2']
    for case in CASES:
        m = simulate(load_scenario(f'config/cases/{case}.yaml', overrides)).metrics
        assert m['status'] == 'converged' and m['visibility_violated'] is False, (case, m['status'])


def test_the_simulated_loop_applies_each_command_latency_s_late():
    case = 'config/cases/case1_general.yaml'
    with pytest.raises(ConfigError, match='latency_s: must be >= 0'):
        load_scenario(case, ['latency_s=-0.1'])
    t = simulate(load_scenario(case, ['latency_s=0.15', 'max_steps=4'])).trajectory
    P, V = t.camera_poses, t.twists
    # [t0, t1): nothing was commanded before; [t1, t2): command 0 for the last 0.05 s of the 0.15 s
    assert np.array_equal(P[1], P[0])
    assert np.allclose(P[2], integrate_twist(P[1], V[0], 0.05), atol=1e-12)
    # [t2, t3): command 0 for 0.05 s more, then command 1
    assert np.allclose(P[3], integrate_twist(integrate_twist(P[2], V[0], 0.05), V[1], 0.05), atol=1e-12)


#: the paper's cases on exact data (no error in the loop), the whole model assumed by robust SOCO
PAPER_CASES = ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
               'case6_noncoplanar')


@pytest.mark.parametrize('case', PAPER_CASES)
def test_robust_soco_keeps_nominal_socos_paths_and_ticks_on_the_paper_cases(case):
    """Issue #9: robust SOCO converges, its camera and image paths within 10% of nominal SOCO's and its
    ticks within 1.3x (the table 'The price of each bound' in docs/robustness.md)."""
    scenario = f'config/cases/{case}.yaml'
    nominal = simulate(load_scenario(scenario, [])).metrics
    robust = simulate(load_scenario(scenario, MODEL)).metrics
    print(f'{case}: ticks {robust["steps"]} / {nominal["steps"]}, camera path '
          f'{robust["camera_path_m"]:.4f} / {nominal["camera_path_m"]:.4f} m, image path '
          f'{robust["feature_path_px_mean"]:.1f} / {nominal["feature_path_px_mean"]:.1f} px')
    assert nominal['status'] == robust['status'] == 'converged'
    assert robust['steps'] <= 1.3 * nominal['steps']
    assert robust['camera_path_m'] == pytest.approx(nominal['camera_path_m'], rel=0.10)
    assert robust['feature_path_px_mean'] == pytest.approx(nominal['feature_path_px_mean'], rel=0.10)
    assert robust['visibility_violated'] is not True
