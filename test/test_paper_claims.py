"""The paper's claims (sections 5-6), measured on the shipped cases in closed loop.

The criteria are socovs_ros.tools.paper_claims, the ones docs/reproduction.md reports: each claim group
is asserted to reproduce, except the two the doc lists as not reproduced. Each run goes through the
same path as socovs-sim and socovs-compare (OpenCV pose estimation of the simulated image points) and
is simulated once for the whole module. A few checks of the measurements themselves come on top.
"""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.tools.paper_claims import CLAIM_GROUPS, Runs

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
SIMULATION_CASES = ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
                    'case5_ibvs_local_minimum', 'case6_noncoplanar', 'case7_noisy_miscalibrated',
                    'case8_noisy_translation')
#: (where, claim) of the claims docs/reproduction.md reports as not reproduced
NOT_REPRODUCED = {('Fig. 6 caption', 'PBVS image trajectories leave the field of view in Case 1'),
                  ('Experiment 3', 'IBVS retreats; SOCO and PBVS do not')}
RUNS = Runs(CASES)


@pytest.mark.parametrize('group', CLAIM_GROUPS, ids=lambda group: group.__name__)
def test_claim_reproduces_as_the_doc_says(group):
    claims = group(RUNS)
    assert claims
    for claim in claims:
        expected = (claim.where, claim.claim) not in NOT_REPRODUCED
        assert claim.reproduced == expected, f'{claim.where}: {claim.claim}: {claim.measured}'


@pytest.mark.parametrize('case', SIMULATION_CASES)
def test_soco_converges_below_the_thresholds_in_every_case(case):
    result = RUNS.get(case, 'soco')
    assert result.status == 'converged', result.reason
    # judged on the true, noise-free state; Cases 7-8 with thresholds sized to their +-2 px noise
    convergence = RUNS.scenario(case).convergence
    assert result.metrics['final_feature_error_px'] <= convergence.feature_px
    assert result.metrics['final_position_error_m'] <= convergence.position_m


@pytest.mark.parametrize('case', ('case2_rot90_border', 'case4_rot180_border'))
def test_soco_keeps_every_recorded_point_inside_the_bounds(case):
    """The trajectory's points themselves, not the run's `visibility_violated` flag the claim uses."""
    result = RUNS.get(case, 'soco')
    u_min, v_min, u_max, v_max = result.trajectory.image_bounds
    points = result.trajectory.features_px
    assert points[..., 0].min() >= u_min and points[..., 0].max() <= u_max
    assert points[..., 1].min() >= v_min and points[..., 1].max() <= v_max
    assert RUNS.metrics(case, 'pbvs')['min_image_margin_px'] < 0.0   # PBVS's points really left


def test_case1_tells_ibvs_and_pbvs_apart():
    """Without it "SOCO's camera path is like PBVS's, its image paths like IBVS's" would say nothing."""
    ibvs, pbvs = RUNS.metrics('case1_general', 'ibvs'), RUNS.metrics('case1_general', 'pbvs')
    assert pbvs['camera_path_m'] < 0.7 * ibvs['camera_path_m']
    assert ibvs['feature_path_px_mean'] < 0.9 * pbvs['feature_path_px_mean']


def test_case5_ibvs_stall_leaves_more_than_10_px():
    ibvs = RUNS.get('case5_ibvs_local_minimum', 'ibvs')
    assert np.linalg.norm(ibvs.trajectory.twists[-2]) < 1e-9
    assert ibvs.metrics['final_feature_error_px'] > 10.0
