"""core.supervisor: every transition of the servo state machine, without ROS."""
import numpy as np
import pytest

from socovs_ros.core.supervisor import (RESUME_FACTOR, ConvergenceThresholds, ServoState, ServoSupervisor,
                                        TickInputs)

THRESHOLDS = ConvergenceThresholds(feature_px=0.5, position_m=0.001, rotation_deg=0.1)
FAR = (100.0, 80.0, 0.5, 30.0)          # (max px, rms px, m, deg)
AT_GOAL = (0.1, 0.1, 0.0001, 0.01)
TWIST = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.02])


def ok():
    return 'ok', '', TWIST


def fails(status='solver_failed', reason='Clarabel did not solve'):
    def law():
        return status, reason, np.zeros(6)
    return law


def must_not_run():
    raise AssertionError('the control law ran although the supervisor had stopped the arm')


def inputs(**changes):
    values = dict(enabled=True, feature_timeout_s=0.3, data_age_s=0.01, errors=FAR)
    values.update(changes)
    return TickInputs(**values)


def supervisor(state=ServoState.SERVOING):
    s = ServoSupervisor(THRESHOLDS, enabled=True)
    s.state = state
    return s


def test_starts_disabled_or_waiting():
    assert ServoSupervisor(THRESHOLDS).state == ServoState.DISABLED
    assert ServoSupervisor(THRESHOLDS, enabled=True).state == ServoState.WAITING


def test_servoing_commands_the_control_law():
    d = supervisor(ServoState.WAITING).step(inputs(), ok)
    assert d.state == ServoState.SERVOING and d.command.publish and np.array_equal(d.command.values, TWIST)


@pytest.mark.parametrize('previous', list(ServoState))
def test_disabled_sends_one_zero_at_the_transition_then_nothing(previous):
    s = supervisor(previous)
    d = s.step(inputs(enabled=False), must_not_run)
    assert d.state == ServoState.DISABLED
    if previous == ServoState.DISABLED:
        assert not d.command.publish
    else:
        assert d.command.publish and not np.any(d.command.values)
    assert not s.step(inputs(enabled=False), must_not_run).command.publish


def test_disabled_reason_says_whether_servoing_could_start():
    s = supervisor(ServoState.DISABLED)
    assert s.step(inputs(enabled=False, waiting='no camera_info yet'), must_not_run).reason == \
        'no camera_info yet'
    assert s.step(inputs(enabled=False), must_not_run).reason == ''


@pytest.mark.parametrize('changes, state, words', [
    (dict(waiting='no camera_info yet'), ServoState.WAITING, 'no camera_info'),
    (dict(data_age_s=None, errors=None), ServoState.WAITING, 'no features yet'),
    (dict(data_age_s=0.31), ServoState.LOST, '0.310 s old'),
    (dict(tracker_lost='1 of 4 dots lost'), ServoState.LOST, 'tracker: 1 of 4 dots lost'),
    (dict(rejected='feature 1 outside the image'), ServoState.LOST, 'rejected: feature 1'),
    (dict(fault='desired_features: goal feature 1 outside'), ServoState.FAULT, 'desired_features'),
])
def test_every_stop_rule_commands_zero_with_its_reason(changes, state, words):
    for previous in (ServoState.SERVOING, ServoState.CONVERGED, ServoState.WAITING):
        d = supervisor(previous).step(inputs(**changes), must_not_run)
        assert d.state == state and words in d.reason
        assert d.command.publish and not np.any(d.command.values)


def test_goal_fault_wins_over_missing_data_and_waiting_over_lost():
    d = supervisor().step(inputs(fault='goal behind', waiting='no camera_info yet', data_age_s=9.0),
                          must_not_run)
    assert d.state == ServoState.FAULT
    d = supervisor().step(inputs(waiting='no goal', data_age_s=9.0), must_not_run)
    assert d.state == ServoState.WAITING


def test_data_age_exactly_at_the_timeout_is_still_usable():
    assert supervisor().step(inputs(data_age_s=0.3), ok).state == ServoState.SERVOING


def test_converged_with_hysteresis():
    s = supervisor()
    assert s.step(inputs(errors=AT_GOAL), must_not_run).state == ServoState.CONVERGED
    # inside RESUME_FACTOR x the threshold it stays converged ...
    near = (0.5 * RESUME_FACTOR - 0.01, 0.5, 0.0001, 0.01)
    assert s.step(inputs(errors=near), must_not_run).state == ServoState.CONVERGED
    # ... beyond it servoing resumes
    assert s.step(inputs(errors=(0.5 * RESUME_FACTOR + 0.01, 0.5, 0.0001, 0.01)), ok).state == \
        ServoState.SERVOING
    # from servoing the plain threshold applies
    assert s.step(inputs(errors=near), ok).state == ServoState.SERVOING
    # the pose error counts too
    assert s.step(inputs(errors=(0.1, 0.1, 0.002, 0.01)), ok).state == ServoState.SERVOING


def test_control_failure_is_a_fault_with_zero_and_the_status():
    d = supervisor().step(inputs(), fails('infeasible', 'λ cannot be met'))
    assert d.state == ServoState.FAULT and d.reason == 'infeasible: λ cannot be met'
    assert not np.any(d.command.values) and d.control_status == 'infeasible'


def test_fallback_answers_and_says_what_it_does_not_enforce():
    d = supervisor().step(inputs(), fails('singular', 'θ = 90°'), fallback=ok)
    assert d.state == ServoState.SERVOING and np.array_equal(d.command.values, TWIST)
    assert 'fallback to ibvs after singular' in d.reason and 'visibility (3.22)' in d.reason
    d = supervisor().step(inputs(), fails('singular', 'θ = 90°'), fallback=fails('bad_input', 'no'))
    assert d.state == ServoState.FAULT and 'the ibvs fallback failed too' in d.reason


def test_recovery_from_lost_and_fault_to_servoing():
    s = supervisor()
    assert s.step(inputs(data_age_s=1.0), must_not_run).state == ServoState.LOST
    assert s.step(inputs(), ok).state == ServoState.SERVOING
    assert s.step(inputs(), fails()).state == ServoState.FAULT
    assert s.step(inputs(), ok).state == ServoState.SERVOING


def test_joint_commands_have_their_own_size():
    s = ServoSupervisor(THRESHOLDS, command_size=5, enabled=True)
    d = s.step(inputs(data_age_s=1.0), must_not_run)
    assert d.command.values.shape == (5,)


def test_stale_joint_states_stop_the_arm_in_joint_space():
    s = ServoSupervisor(THRESHOLDS, command_size=5, enabled=True)
    d = s.step(inputs(joint_age_s=0.25, joint_timeout_s=0.2), must_not_run)
    assert d.state == ServoState.LOST and 'joint_states are 0.250 s old' in d.reason
    assert s.step(inputs(joint_age_s=0.1, joint_timeout_s=0.2), ok).state == ServoState.SERVOING


def test_a_control_law_that_raises_is_a_fault_never_an_exception():
    def broken():
        raise AttributeError("'NoneType' object has no attribute 'latency_s'")
    d = supervisor().step(inputs(), broken)
    assert d.state == ServoState.FAULT and 'internal error: AttributeError' in d.reason
    assert not np.any(d.command.values)
    d = supervisor().step(inputs(), fails('singular', 'θ = 90°'), fallback=broken)
    assert d.state == ServoState.FAULT and 'the ibvs fallback failed too' in d.reason
