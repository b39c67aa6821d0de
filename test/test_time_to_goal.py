"""socovs-compare --time-to-goal (socovs_ros.tools.time_to_goal): SOCO and IBVS under the same velocity
limits, on the simulator's servo loop; the table's rows come from the runs."""
from pathlib import Path

from socovs_ros.tools.time_to_goal import LIMITS, best, markdown, shipped, study

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'


def test_soco_at_its_best_is_no_slower_than_ibvs_at_its_best_under_the_same_limits():
    # issue #15: at the best setting of each (here λ 0.9 / 0.4 against gains 0.1 / 0.6), SOCO reaches the
    # goal of the paper's experiment 1 no later than IBVS, inside the node's default velocity limits
    table = study([CASES / 'exp1_translation.yaml'], lambdas=(0.9, 0.4))
    runs = table['exp1_translation']
    soco, ibvs = best(runs['soco']), best(runs['ibvs'])
    assert soco is not None and ibvs is not None
    assert soco[1].seconds <= ibvs[1].seconds
    assert soco[0] == 0.4 and runs['soco'][0.4].seconds < runs['soco'][0.9].seconds   # faster at lower λ
    text = markdown(table, 'this machine')
    assert f'{LIMITS[0]:g} m/s' in text
    row = next(line for line in text.splitlines() if line.startswith('| exp1_translation |'))
    assert f'{soco[1].seconds:.1f} s (0.4)' in row and f'{soco[1].seconds / ibvs[1].seconds:.2f}' in row


def test_the_shipped_a255_settings_are_as_fast_as_ibvs_at_its_best_gain_under_the_same_limits():
    # issue #15 part 5: config/crs_a255.yaml's τ with its own limits, bounds and thresholds, the arm's
    # drives (a lagging velocity loop saturating at the accelerations): SOCO within 5% of IBVS at its
    # fastest gain (measured 1.04x on experiment 1, 1.00x on 3); on the border task IBVS never converges
    cases = ('a255_exp1_translation', 'a255_exp3_rot60', 'a255_border_rot90')
    table = shipped(gains=(0.2, 0.4, 0.6), cases=cases)
    for name in ('a255_exp1_translation', 'a255_exp3_rot60'):
        soco, ibvs = table[name]['soco'], best(table[name]['ibvs'])
        assert soco.converged and soco.inside and ibvs is not None, (name, soco, ibvs)
        assert soco.seconds <= 1.05 * ibvs[1].seconds, (name, soco.seconds, ibvs)
    border = table['a255_border_rot90']
    assert border['soco'].converged and border['soco'].inside, border['soco']
    assert best(border['ibvs']) is None
    text = markdown({}, 'this machine', table)
    assert '## As shipped: config/crs_a255.yaml' in text and 'convergence_time_constant 0.1 s' in text
    row = next(line for line in text.splitlines() if line.startswith('| a255_border_rot90 |'))
    assert 'none converged' in row
