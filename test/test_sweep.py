"""socovs-sweep: seeded tasks, the same table in one process, a process pool and a Dask cluster, the CLI."""
import json
import re
import shutil

import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import points_in_frame
from socovs_ros.tools import sweep_cli
from socovs_ros.tools.sweep import draw_task, load_spec, statistics, task_scenario, wilson_interval

SPEC = 'config/sweeps/robustness_1000.yaml'
TASKS = 3


@pytest.fixture(scope='module')
def spec():
    return load_spec(SPEC, TASKS)


@pytest.fixture(scope='module')
def single(spec):
    return sweep_cli.run_all(spec, workers=1)


def test_the_shipped_spec_has_1000_tasks_and_the_four_methods():
    shipped = load_spec(SPEC)
    assert shipped.tasks >= 1000
    assert set(shipped.methods) == {'nominal SOCO', 'robust SOCO', 'IBVS', 'PBVS'}


def test_a_task_is_drawn_from_the_seed_and_its_index_alone_within_the_stated_ranges(spec):
    assert draw_task(spec, 5) == draw_task(spec, 5) and draw_task(spec, 5) != draw_task(spec, 6)
    for i in range(20):
        drawn = draw_task(spec, i)['drawn']
        assert abs(drawn['rotation_deg']) <= 180 and max(map(abs, drawn['tilt_deg'])) <= 8
        scenario = task_scenario(spec, i, 'robust SOCO')
        belief, true = scenario.controller_camera, scenario.camera
        assert abs(belief.fx / true.fx - 1) <= 0.1 and abs(belief.cy - true.cy) <= 20
        uv = true.project(points_in_frame(scenario.initial_pose, scenario.target_points))
        margin = min((uv - 10.0).min(), (500.0 - uv).min())
        assert 1.0 - 1e-6 <= margin <= 30.0 + 1e-6   # the start is near the border, as drawn
        assert scenario.controller.uncertainty is not None and scenario.latency_s == pytest.approx(0.033)


def test_the_pool_gives_the_same_results_as_one_process(spec, single):
    assert [r['index'] for r in single] == list(range(TASKS))
    assert sweep_cli.run_all(spec, workers=2) == single
    assert statistics(spec, single) == statistics(spec, sweep_cli.run_all(spec, workers=1))


def test_a_local_dask_cluster_gives_the_same_results(spec, single):
    distributed = pytest.importorskip('distributed')
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert sweep_cli.run_all(spec, workers=1, dask_address=cluster.scheduler_address) == single


def test_an_unreachable_dask_scheduler_is_one_line_and_exit_2(capsys, monkeypatch):
    pytest.importorskip('distributed')
    monkeypatch.setattr(sweep_cli, 'DASK_CONNECT_TIMEOUT_S', 1)
    assert sweep_cli.main([SPEC, '--tasks', '1', '--dask', 'tcp://127.0.0.1:1']) == 2
    err = capsys.readouterr().err
    assert err.startswith('socovs-sweep: error: --dask tcp://127.0.0.1:1: cannot connect')
    assert err.count('\n') == 1


def test_wilson_intervals_match_published_values():
    # Newcombe (1998), Statistics in Medicine 17:857-872, Table I, method 3 (Wilson score)
    for (k, n), (lo, hi) in (((81, 263), (0.2553, 0.3662)), ((15, 148), (0.0624, 0.1605)),
                             ((0, 20), (0.0, 0.1611)), ((1, 29), (0.0061, 0.1718))):
        assert wilson_interval(k, n) == pytest.approx((lo, hi), abs=1e-4)


def test_the_cli_writes_the_table_plot_and_doc_block(tmp_path, capsys):
    doc = tmp_path / 'doc.md'
    doc.write_text(f'# title\n\n{sweep_cli.BEGIN}\nold\n{sweep_cli.END}\n\ntail\n')
    code = sweep_cli.main([SPEC, '--tasks', '2', '--workers', '1', '--out', str(tmp_path / 'out'),
                           '--update-doc', str(doc)])
    assert code == 0
    table = (tmp_path / 'out' / 'robustness_1000.md').read_text()
    assert '| robust SOCO |' in table and 'converged inside the bounds' in table
    text = doc.read_text()
    assert 'old' not in text and table in text and text.endswith('tail\n')
    data = json.loads((tmp_path / 'out' / 'robustness_1000.json').read_text())
    assert len(data['tasks']) == 2 and (tmp_path / 'out' / 'robustness_1000.png').stat().st_size > 10_000
    assert 'tasks' in capsys.readouterr().err   # the progress bar


@pytest.mark.parametrize('edit, message', [
    (('tasks: 1000', 'tasks: 0'), 'tasks: expected an integer >= 1'),
    (('rotation_deg: 180', 'rotation_deg: -5'), 'draw.rotation_deg: must be >= 0.0'),
    (('noise_px: [0.0, 1.0]', 'noise_px: [1.0, 0.0]'), 'draw.noise_px: expected [low, high]'),
    (('uncertainty_focal_rel: 0.1', 'uncertainty_focal_rel: 1.5'),
     'methods.robust SOCO: controller.uncertainty_focal_rel: must lie in'),
    (('tilt_deg: 8', 'tilts: 8'), 'draw: unknown key tilts'),
])
def test_a_bad_spec_is_one_line_naming_the_field_and_exit_2(tmp_path, capsys, edit, message):
    (tmp_path / 'cases').mkdir()
    shutil.copy('config/cases/case2_rot90_border.yaml', tmp_path / 'cases')
    (tmp_path / 'sweeps').mkdir()
    text = open(SPEC).read()
    assert edit[0] in text
    (tmp_path / 'sweeps' / 'bad.yaml').write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_spec(tmp_path / 'sweeps' / 'bad.yaml')
    assert sweep_cli.main([str(tmp_path / 'sweeps' / 'bad.yaml')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and message in err and 'Traceback' not in err


def test_statistics_count_each_rate(spec, single):
    table = statistics(spec, single)
    for method, row in table.items():
        runs = [r['runs'][method] for r in single]
        assert row['converged']['count'] == sum(m['status'] == 'converged' for m in runs)
        assert row['bounds held']['count'] == sum(m['visibility_violated'] is False for m in runs)
        lo, hi = row['converged']['ci']
        assert lo <= row['converged']['p'] <= hi
        assert np.isfinite(row['retreat_m'][0])


def test_wilson_intervals_hold_the_proportion_and_the_plot_draws_0_and_100_percent(tmp_path):
    for n in range(1, 300):
        for k in (0, 1, n // 2, n - 1, n):
            low, high = wilson_interval(k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0, (k, n)
    # the crash of issue #17: a method at 0 % and 100 % gave matplotlib a negative yerr
    from types import SimpleNamespace
    from socovs_ros.tools.sweep import RATES
    rows = {method: {rate: {'p': k / 14, 'ci': wilson_interval(k, 14)} for rate in RATES}
            for method, k in (('none', 0), ('all', 14))}
    path = tmp_path / 'rates.png'
    sweep_cli.plot(SimpleNamespace(name='edge', tasks=14), rows, path)
    assert path.stat().st_size > 1000
