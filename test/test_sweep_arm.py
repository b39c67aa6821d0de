"""socovs-sweep on an arm (issue #15 part 3): tasks drawn around the A255 case's start, the controller's
hand-eye, joint and camera errors within the drawn bounds, the continuous margin and the time to goal
in the table, and config/sweeps/a255_robust_1000.yaml's robust bounds covering its draws."""
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, points_in_frame, theta_u
from socovs_ros.core.robot import joint_margins
from socovs_ros.tools import sweep_cli
from socovs_ros.tools.sweep import CONTINUOUS_SLACK_PX, draw_task, load_spec, statistics, task_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / 'config' / 'sweeps' / 'a255_robust_1000.yaml'
TASKS = 20


def _spec_file(tmp_path, edit=lambda data: None, name='arm.yaml', robust=False) -> Path:
    """The shipped arm spec with its nominal method only (or both, `robust`), the base made absolute,
    then `edit`ed."""
    data = yaml.safe_load(SHIPPED.read_text())
    if not robust:
        data['methods'] = {'nominal': data['methods']['nominal']}
    data['base'] = str((SHIPPED.parent / data['base']).resolve())
    edit(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope='module')
def spec(tmp_path_factory):
    return load_spec(_spec_file(tmp_path_factory.mktemp('spec')), TASKS)


def test_the_shipped_spec_has_1000_tasks_nominal_and_robust_whose_bounds_cover_the_draws():
    data = yaml.safe_load(SHIPPED.read_text())
    assert data['tasks'] == 1000 and set(data['methods']) == {'nominal', 'robust'}
    assert not any(k.startswith('uncertainty_') for k in data['methods']['nominal'])
    robust, draw = data['methods']['robust'], data['draw']
    assert robust['uncertainty_focal_rel'] >= draw['focal_rel']
    assert robust['uncertainty_principal_px'] >= draw['principal_px']
    assert robust['uncertainty_noise_px'] >= draw['noise_px'][1]
    assert robust['uncertainty_latency_s'] >= draw['latency_s'][1]
    assert robust['uncertainty_hand_eye_deg'] >= draw['hand_eye_deg']
    assert robust['uncertainty_hand_eye_m'] >= draw['hand_eye_m']
    assert robust['uncertainty_joint_rad'] >= draw['joint_offset_rad']
    base = yaml.safe_load((SHIPPED.parent / data['base']).read_text())
    assert base['robot'] and base['controller']['space'] == 'joint'


def test_a_task_is_drawn_from_the_seed_and_its_index_alone(spec):
    assert draw_task(spec, 3) == draw_task(spec, 3) and draw_task(spec, 3) != draw_task(spec, 4)
    assert any(draw_task(spec, i)['drawn']['start_draws'] > 1 for i in range(TASKS))   # some redrawn


def test_every_drawn_error_is_within_its_bound_and_the_start_in_view_near_the_border(spec):
    sizes = []
    for i in range(TASKS):
        s = task_scenario(spec, i, 'nominal')
        robot, drawn = s.robot, draw_task(spec, i)['drawn']
        base_q = np.array(spec.base['robot']['initial_joints'])
        assert np.abs(robot.initial_joints - base_q).max() <= 0.03
        assert joint_margins(robot.model, robot.initial_joints).min() >= 0.02
        uv = s.camera.project(points_in_frame(s.initial_pose, s.target_points))
        margin = min((uv - 10.0).min(), (np.array([630.0, 470.0]) - uv).min())
        assert 1.0 <= margin <= 8.0                                     # inside the 10 px bounds, near them
        error = invert_transform(robot.hand_eye) @ robot.controller_hand_eye
        angle, shift = np.degrees(np.linalg.norm(theta_u(error[:3, :3]))), np.linalg.norm(error[:3, 3])
        assert angle == pytest.approx(drawn['hand_eye_deg'], abs=1e-9) and angle <= 1.0
        assert shift == pytest.approx(drawn['hand_eye_m'], abs=1e-12) and shift <= 0.003
        assert np.abs(robot.joint_offset_rad).max() <= 0.005
        assert abs(s.controller_camera.fx / s.camera.fx - 1) <= 0.02 + 1e-12
        assert abs(s.controller_camera.cx - s.camera.cx) <= 5.0
        assert 0.0 <= s.latency_s <= 0.05 and 0.0 <= s.noise_px <= 0.5
        assert np.array_equal(s.desired_pose, task_scenario(spec, 0, 'nominal').desired_pose)
        sizes.append((angle, shift))
    assert np.ptp(np.array(sizes), axis=0).min() > 0.0                  # the sizes are drawn, not fixed


def test_a_start_window_no_draw_can_meet_is_one_line_naming_the_key(tmp_path, capsys):
    path = _spec_file(tmp_path, lambda d: d['draw'].update(start_margin_px=[300.0, 400.0]))
    with pytest.raises(ConfigError, match=r'draw.joint_start_rad: task 0 found no start with the target '
                                          r'300..400 px inside the bounds'):
        load_spec(path)
    assert sweep_cli.main([str(path)]) == 2
    assert capsys.readouterr().err.count('\n') == 1


@pytest.mark.parametrize('edit, message', [
    (lambda d: d['draw'].update(rotation_deg=10.0),
     'draw.rotation_deg: the start of a task on an arm is drawn by joint_start_rad'),
    (lambda d: d.update(base=str(ROOT / 'config' / 'cases' / 'case2_rot90_border.yaml')),
     "draw.joint_start_rad: an arm's draw: the base scenario has no robot: section"),
    (lambda d: d['draw'].update(hand_eye_deg=-1.0), 'draw.hand_eye_deg: must be >= 0.0'),
])
def test_a_draw_for_the_wrong_kind_of_task_is_refused(tmp_path, edit, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_spec(_spec_file(tmp_path, edit))


def test_the_arm_sweep_runs_and_its_table_has_the_continuous_margin_and_the_time_to_goal(tmp_path):
    path = _spec_file(tmp_path)
    code = sweep_cli.main([str(path), '--tasks', '3', '--workers', '2', '--out', str(tmp_path / 'out')])
    assert code == 0
    data = json.loads((tmp_path / 'out' / 'a255_robust_1000.json').read_text())
    runs = [task['runs']['nominal'] for task in data['tasks']]
    assert len(runs) == 3 and all(r['time_s'] == pytest.approx(0.1 * r['steps']) for r in runs)
    assert data['tasks'] == sweep_cli.run_all(load_spec(path, 3), workers=1)   # same in one process
    row = statistics(load_spec(path, 3), data['tasks'])['nominal']
    margins = [r['min_bounds_margin_px'] for r in runs]
    assert row['continuous margin >= -0.01 px']['count'] == sum(m >= CONTINUOUS_SLACK_PX for m in margins)
    assert row['margin_px'][0] == min(margins)
    converged = [r['time_s'] for r in runs if r['status'] == 'converged']
    assert converged and row['time_s'][0] == pytest.approx(np.median(converged))
    table = (tmp_path / 'out' / 'a255_robust_1000.md').read_text()
    assert 'continuous margin >= -0.01 px' in table and 'time to goal median / p95 (s)' in table
    assert '| nominal |' in table


def test_robust_joint_space_converges_inside_the_bounds_on_the_arm_tasks(tmp_path):
    """Robust joint-space SOCO on the shipped spec's first 6 tasks, every drawn error within its bounds:
    converged, and the continuous margin of the true points (10 samples per tick) >= -0.01 px."""
    path = _spec_file(tmp_path, robust=True)
    assert sweep_cli.main([str(path), '--tasks', '6', '--workers', '1', '--out', str(tmp_path / 'out')]) == 0
    data = json.loads((tmp_path / 'out' / 'a255_robust_1000.json').read_text())
    runs = [task['runs']['robust'] for task in data['tasks']]
    assert all(r['status'] == 'converged' for r in runs), [r['status'] for r in runs]
    assert min(r['min_bounds_margin_px'] for r in runs) >= CONTINUOUS_SLACK_PX
