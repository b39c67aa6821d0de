"""The A255 scenarios in the simulator, three ways each: joint-space SOCO, camera-twist SOCO with the
ω_y mask executed by damped least squares, and IBVS in joint space (issue 8, "What it must show").

Joint-space SOCO must converge, keep every TRUE image point inside the image (and the bounds of
(3.22) where set) and every joint inside its range less the margin, with the error cone (3.17) holding
for the motion that is executed. The camera-twist version is measurably worse where the arm's range is
not {ω_y = 0}; the numbers asserted here are those of docs/joint_space.md.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import main, simulate

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
A255_CASES = ('a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60', 'a255_border_rot90',
              'a255_border_rot90_far')
WAYS = {'joint': ([], None), 'camera': (['controller.space=camera'], None), 'ibvs': ([], 'ibvs')}


@pytest.fixture(scope='module')
def runs():
    """metrics[case][way] of every A255 case run three ways."""
    return {case: {way: simulate(load_scenario(CASES / f'{case}.yaml', overrides), method).metrics
                   for way, (overrides, method) in WAYS.items()} for case in A255_CASES}


@pytest.mark.parametrize('case', A255_CASES)
def test_joint_space_soco_converges_inside_the_image_and_the_joint_ranges(runs, case):
    m = runs[case]['joint']
    assert m['status'] == 'converged' and m['space'] == 'joint'
    assert m['min_image_margin_px'] > 0.0 and m['visibility_violated'] in (None, False)
    assert m['min_joint_margin'] >= 0.02 - 1e-9 and not m['joint_limits_violated']
    assert m['max_joint_speed_ratio'] <= 1.0
    assert m['max_twist_mismatch'] == 0.0 and m['error_cone_violations'] == 0


def test_on_the_border_case_the_camera_twist_version_passes_a_joint_limit(runs):
    """The retreat the rotation needs pulls the shoulder back: joint space holds it at the margin,
    the executed camera twist passes the shoulder's range (by 0.013 rad at tick 12), IBVS stops."""
    joint, camera, ibvs = (runs['a255_border_rot90'][way] for way in ('joint', 'camera', 'ibvs'))
    assert joint['min_joint_margin'] == pytest.approx(0.02, abs=1e-9)
    assert joint['visibility_violated'] is False
    assert camera['status'] == 'joint_limit' and camera['joint_limits_violated']
    assert camera['min_joint_margin'] < -0.01
    assert camera['max_twist_mismatch'] > 0.04 and camera['error_cone_violations'] > 0
    assert ibvs['status'] == 'joint_limit' and not ibvs['joint_limits_violated']


def test_farther_out_joint_space_keeps_clear_of_the_limit_the_camera_twist_version_passes(runs):
    """a255_border_rot90_far: the shoulder has 0.37 rad of room. Joint-space SOCO's own plan (it turns
    about ω_y where the arm does) never comes within 0.1 rad of a limit; the masked twist, executed,
    still drives the shoulder past its range; IBVS stops with joint_limit."""
    joint, camera, ibvs = (runs['a255_border_rot90_far'][way] for way in ('joint', 'camera', 'ibvs'))
    assert joint['min_joint_margin'] > 0.1
    assert camera['status'] == 'joint_limit' and camera['min_joint_margin'] < 0.0
    assert camera['max_twist_mismatch'] > 0.05
    assert ibvs['status'] == 'joint_limit' and not ibvs['joint_limits_violated']


def test_with_a_rotation_about_the_missing_axis_the_executed_twist_breaks_the_error_cone(runs):
    """Experiment 2 (a 5° rotation, translations): the masked twist is not in the arm's range; its
    least-squares execution misses the plan by up to 3% and violates (3.17) on most ticks."""
    joint, camera = runs['a255_exp2_pitch']['joint'], runs['a255_exp2_pitch']['camera']
    assert camera['status'] == 'converged'
    assert camera['max_twist_mismatch'] > 0.02 and camera['error_cone_violations'] > 0.5 * camera['steps']
    assert camera['max_error_cone_excess'] > 5e-4
    assert joint['error_cone_violations'] == 0 and joint['max_twist_mismatch'] == 0.0


def test_where_the_mask_is_nearly_exact_the_two_versions_differ_little(runs):
    """Experiment 3: small mismatch (0.6%) and a few violations; Experiment 1 (a pure translation):
    none to speak of. The camera-twist version is NOT measurably worse there (same ticks, paths)."""
    exp3, exp1 = runs['a255_exp3_rot60'], runs['a255_exp1_translation']
    assert 0.001 < exp3['camera']['max_twist_mismatch'] < 0.02
    assert exp3['camera']['error_cone_violations'] > 0
    assert exp1['camera']['max_twist_mismatch'] < 1e-4 and exp1['camera']['error_cone_violations'] == 0
    for case in (exp1, exp3):
        assert case['camera']['steps'] == pytest.approx(case['joint']['steps'], abs=2)
        assert case['camera']['camera_path_m'] == pytest.approx(case['joint']['camera_path_m'], rel=0.01)


@pytest.mark.parametrize('case', A255_CASES[:3])
def test_ibvs_in_joint_space_converges_on_the_experiments(runs, case):
    m = runs[case]['ibvs']
    assert m['status'] == 'converged' and m['min_joint_margin'] > 0.02 and m['max_joint_speed_ratio'] <= 1.0


def test_socovs_sim_json_and_plot_carry_the_joint_metrics(tmp_path, capsys):
    out = tmp_path / 'run.json'
    code = main([str(CASES / 'a255_exp3_rot60.yaml'), '--json', str(out), '--plot', str(tmp_path)])
    assert code == 0
    metrics = json.loads(out.read_text())
    for key in ('min_joint_margin', 'joint_limits_violated', 'max_joint_speed_ratio', 'max_twist_mismatch'):
        assert key in metrics
    assert 'arm (joint space)' in capsys.readouterr().out
    assert (tmp_path / 'a255_exp3_rot60_soco_joint_space.png').stat().st_size > 10_000


def _scenario_with(tmp_path, text: str, name='bad.yaml') -> Path:
    path = tmp_path / name
    urdf = CASES.parent / 'robots' / 'crs_a255.urdf'
    base = (CASES / 'a255_exp3_rot60.yaml').read_text().replace('../robots/crs_a255.urdf', str(urdf))
    path.write_text(text(base))
    return path


@pytest.mark.parametrize('edit, message', [
    (lambda s: s.replace('/robots/crs_a255.urdf', '/robots/nowhere.urdf'),
     'robot.model: robot model .*nowhere.urdf: cannot read it'),
    (lambda s: s.replace('  initial_joints: [0.01568, 0.6593, -0.08455, 0.99605, 2.64511]',
                         '  initial_joints: [0.0, 0.6]'),
     'robot.initial_joints: expected a list of 5 numbers'),
    (lambda s: s.replace('  initial_joints: [0.01568, 0.6593, -0.08455, 0.99605, 2.64511]',
                         '  initial_joints: [0.0, 2.5, 0.0, 0.0, 0.0]'),
     'robot.initial_joints: shoulder = 2.5 is outside its range'),
    (lambda s: s.replace('  tip_link: tool0', '  tip_link: tool0\n  gripper: true'),
     'robot: unknown key gripper'),
    (lambda s: s.replace('  tip_link: tool0', '  tip_link: camera_link'),
     "robot.model: URDF: link 'camera_link' is not defined"),
    (lambda s: s.replace('  target_in_base: ', '  target_in_bse: '), 'robot: unknown key target_in_bse'),
    (lambda s: s.replace('robot:', 'initial_pose: {xyz: [0, 0, 0.2], rpy_deg: [180, 0, 0]}\nrobot:'),
     'initial_pose: robot.initial_joints replaces it'),
    (lambda s: s.replace('  joint_limit_margin: 0.02', '  joint_limit_margin: -1'),
     r'controller.joint_limit_margin: must lie in \[0, 1\]'),
    (lambda s: s.replace('space: joint', 'space: cartesian'),
     'controller.space: expected one of camera, joint'),
])
def test_a_malformed_robot_section_is_one_line_naming_the_field_and_exit_2(tmp_path, capsys, edit, message):
    path = _scenario_with(tmp_path, edit)
    with pytest.raises(ConfigError, match=message):
        load_scenario(path)
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('socovs-sim: error: ')


def test_joint_space_without_a_robot_and_an_unsupported_urdf_are_refused(tmp_path):
    text = (CASES / 'exp3_rot60.yaml').read_text()
    no_robot = text.replace('  method: soco\n', '  method: soco\n  space: joint\n')
    (tmp_path / 'no_robot.yaml').write_text(no_robot)
    with pytest.raises(ConfigError, match='controller.space: joint space needs a robot: section'):
        load_scenario(tmp_path / 'no_robot.yaml')
    urdf = (CASES.parent / 'robots' / 'crs_a255.urdf').read_text()
    urdf = urdf.replace('type="revolute"', 'type="floating"', 1)
    (tmp_path / 'floating.urdf').write_text(urdf)
    path = _scenario_with(tmp_path, lambda s: s.replace(str(CASES.parent / 'robots' / 'crs_a255.urdf'),
                                                        'floating.urdf'))
    with pytest.raises(ConfigError, match="robot.model: URDF joint waist: type 'floating' is not supported"):
        load_scenario(path)


def test_the_experiments_placements_are_those_their_derivation_gives():
    """`joint_space_report --place` (least squares on the arm) reproduces the case files' numbers."""
    from socovs_ros.tools.joint_space_report import placements
    for case, (T_base_target, _, q0, millimetres, degrees) in placements().items():
        arm = load_scenario(CASES / f'{case}.yaml').robot
        assert np.abs(arm.T_base_target - T_base_target).max() < 1e-5      # the files round to 1e-4 deg
        assert np.abs(arm.initial_joints - q0).max() <= 5e-6               # ... and to 1e-5 rad
        assert millimetres < 0.02 and degrees < 0.13
