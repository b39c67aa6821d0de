"""The arm's errors in a scenario's robot: section (issue #15 part 3): the believed hand-eye
(robot.controller_hand_eye), the measured-joint offset (robot.joint_offset_rad), a true latency with an
arm, and the robust bounds in joint space."""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, transform_from_xyz_rpy_deg
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import main

CASE = Path(__file__).resolve().parents[1] / 'config' / 'cases' / 'a255_exp1_translation.yaml'
BELIEVED = {'xyz': [0.005, 0.0, 0.05], 'rpy_deg': [2.0, 0.0, 0.0]}
HAND_EYE_ERROR = 'robot.controller_hand_eye={xyz: [0.005, 0.0, 0.05], rpy_deg: [2.0, 0.0, 0.0]}'
OFFSET = [0.01, -0.01, 0.01, 0.0, 0.02]


def test_without_the_new_keys_the_belief_is_the_truth():
    robot = load_scenario(CASE).robot
    assert robot.controller_model is robot.model
    assert np.array_equal(robot.controller_hand_eye, robot.hand_eye)
    assert np.array_equal(robot.joint_offset_rad, np.zeros(5))
    q = robot.initial_joints
    assert np.array_equal(robot.measured_joints(q), q)


def test_the_believed_hand_eye_is_the_controllers_model_and_the_truth_keeps_the_true_one():
    exact, believed = load_scenario(CASE), load_scenario(CASE, [HAND_EYE_ERROR])
    robot, q = believed.robot, believed.robot.initial_joints
    T_tip = exact.robot.model.forward(q) @ invert_transform(exact.robot.hand_eye)   # base -> tool0
    expected = T_tip @ transform_from_xyz_rpy_deg(BELIEVED['xyz'], BELIEVED['rpy_deg'])
    assert np.allclose(robot.controller_model.forward(q), expected, atol=1e-12)
    assert np.array_equal(robot.controller_hand_eye,
                          transform_from_xyz_rpy_deg(BELIEVED['xyz'], BELIEVED['rpy_deg']))
    # the truth: the same arm, camera, start pose as without the belief
    assert np.array_equal(robot.model.forward(q), exact.robot.model.forward(q))
    assert np.array_equal(believed.initial_pose, exact.initial_pose)
    assert np.array_equal(robot.hand_eye, exact.robot.hand_eye)


def test_a_joint_offset_changes_the_measured_joints_and_nothing_of_the_truth():
    exact, offset = load_scenario(CASE), load_scenario(CASE, [f'robot.joint_offset_rad={OFFSET}'])
    q = offset.robot.initial_joints
    assert np.allclose(offset.robot.measured_joints(q) - q, OFFSET, atol=1e-15)
    assert np.array_equal(offset.initial_pose, exact.initial_pose)
    assert np.array_equal(q, exact.robot.initial_joints)
    assert offset.robot.controller_model is offset.robot.model


def test_an_arm_takes_a_true_latency():
    assert load_scenario(CASE, ['latency_s=0.3']).latency_s == pytest.approx(0.3)


@pytest.mark.parametrize('override, message', [
    ('robot.joint_offset_rad=[0.1, 0.2]', 'robot.joint_offset_rad: expected a list of 5 numbers'),
    ('robot.joint_offset_rad=0.1', 'robot.joint_offset_rad: expected a list of 5 numbers'),
    ('robot.controller_hand_eye={xyz: [0, 0]}', 'robot.controller_hand_eye.xyz: expected a list of 3'),
    ('robot.controller_hand_eye={xyz: [0, 0, 0.05], rpy: [0, 0, 0]}',
     'robot.controller_hand_eye: unknown key rpy'),
    ('robot.controller_hand_eye=5', 'robot.controller_hand_eye: expected a mapping'),
])
def test_a_malformed_arm_error_is_one_line_naming_the_field(capsys, override, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(CASE, [override])
    assert main([str(CASE), '--set', override]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and message in err and 'Traceback' not in err


def test_robust_soco_in_joint_space_gets_its_bounds():
    """The joint-space program is robust (issue #15.3): the bounds reach the controller in either space."""
    robust = ['controller.uncertainty_focal_rel=0.05', 'controller.uncertainty_hand_eye_deg=1.0']
    loaded = load_scenario(CASE, robust)
    assert loaded.controller.space == 'joint' and loaded.parameters['uncertainty_focal_rel'] == 0.05
    assert loaded.controller.uncertainty.hand_eye_deg == 1.0
    assert load_scenario(CASE, robust + ['controller.space=camera']).controller.uncertainty is not None
