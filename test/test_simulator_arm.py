"""The simulated arm under the controller's errors (issue #15 part 3): a believed hand-eye, an offset
of the measured joints, and the scenario's true latency executed on the arm's drives."""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core import simulator
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.session import ServoSession
from socovs_ros.tools.sim_cli import simulate

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
EXP1 = CASES / 'a255_exp1_translation.yaml'
HAND_EYE_EXACT = 'robot.controller_hand_eye={xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}'
HAND_EYE_ERROR = 'robot.controller_hand_eye={xyz: [0.005, 0.0, 0.05], rpy_deg: [2.0, 0.0, 0.0]}'
OFFSET = [0.01, -0.01, 0.01, 0.0, 0.02]
DRIVE = ('robot.joint_limits=../ros2_control/crs_a255_joint_limits.yaml', 'robot.time_constant_s=0.05',
         'robot.saturate_acceleration=true')
#: a255_exp1_translation on main at 10a12f2 (before the arm's latency and errors existed), ideal drive
#: and the 50 ms velocity loop: ticks, the final true joints, the continuous margin, the camera path
MAIN_10A12F2 = {
    (): (229, [-0.012565659031033944, 0.7138221585807991, -0.007923810398782526, 0.8648979275994763,
               1.570733350479874], 73.21222533209937, 0.06730045198682369),
    ('robot.time_constant_s=0.05',): (
        228, [-0.012565764228440574, 0.7138246500931917, -0.00792262917592057, 0.8648954375231338,
              1.5707332453082714], 73.21461199154501, 0.06730160199557714)}
WALL_TIME = ('solve_time_us_median', 'solve_time_us_p99')


def _same_run(a, b) -> bool:
    """Two runs are the same: every metric but the wall-clock solve times, every joint, every twist."""
    return ({k: v for k, v in a.metrics.items() if k not in WALL_TIME}
            == {k: v for k, v in b.metrics.items() if k not in WALL_TIME}
            and np.array_equal(a.joint_positions, b.joint_positions)
            and np.array_equal(a.joint_velocities, b.joint_velocities)
            and np.array_equal(a.trajectory.twists, b.trajectory.twists))


@pytest.fixture
def session_joints(monkeypatch):
    """Every joint_positions(stamp, q) the servo session is given, in order."""
    calls = []
    original = ServoSession.joint_positions

    def record(self, stamp, q, now, *args, **kwargs):
        calls.append(np.array(q, dtype=float))
        return original(self, stamp, q, now, *args, **kwargs)
    monkeypatch.setattr(ServoSession, 'joint_positions', record)
    return calls


@pytest.fixture(scope='module')
def exp1():
    return simulate(load_scenario(EXP1))


# ------------------------------------------------------------------------------- believed hand-eye
def test_an_exact_believed_hand_eye_runs_as_before(exp1):
    assert _same_run(simulate(load_scenario(EXP1, [HAND_EYE_EXACT])), exp1)


def test_a_hand_eye_error_makes_the_executed_twist_miss_the_plan_and_the_mild_case_still_converges(
        exp1, monkeypatch):
    """2° and 5 mm off: the session plans with the believed arm (it is the model it gets), the true arm
    executes its q̇, so the camera twist that happens is not the planned one."""
    models = []
    original = ServoSession.set_robot
    monkeypatch.setattr(ServoSession, 'set_robot', lambda self, model, *a: models.append(model)
                        or original(self, model, *a))
    scenario = load_scenario(EXP1, [HAND_EYE_ERROR])
    m = simulate(scenario).metrics
    q = scenario.robot.initial_joints
    assert len(models) == 1
    assert np.array_equal(models[0].forward(q), scenario.robot.controller_model.forward(q))
    assert exp1.metrics['max_twist_mismatch'] == 0.0
    assert m['space'] == 'joint' and m['max_twist_mismatch'] > 0.01
    assert m['status'] == 'converged' and m['final_feature_error_px'] <= 0.5
    assert m['min_joint_margin'] > 0.02 and m['min_bounds_margin_px'] > 0.0


def test_a_camera_space_driver_uses_the_believed_hand_eye():
    """Camera space: exp1's masked twist is executed almost exactly by damped least squares of the true
    arm (< 1e-4); with the believed hand-eye 2° off, the driver misses it by percents."""
    exact = simulate(load_scenario(EXP1, ['controller.space=camera'])).metrics
    wrong = simulate(load_scenario(EXP1, ['controller.space=camera', HAND_EYE_ERROR])).metrics
    assert exact['max_twist_mismatch'] < 1e-4 < 0.01 < wrong['max_twist_mismatch']
    assert wrong['status'] == 'converged'


# ------------------------------------------------------------------------------ measured joints
def test_a_joint_offset_is_what_the_controller_measures_and_the_truth_moves_from_the_true_joints(
        exp1, session_joints):
    scenario = load_scenario(EXP1, [f'robot.joint_offset_rad={OFFSET}'])
    result = simulate(scenario)
    measured, true = np.array(session_joints), result.joint_positions
    assert len(measured) == result.steps
    assert np.allclose(measured - true[:len(measured)], OFFSET, atol=1e-12)      # the controller's belief
    assert np.array_equal(true[0], scenario.robot.initial_joints)               # the truth's start
    executed = true[0] + np.cumsum(result.joint_commands * scenario.dt, axis=0)  # the truth: q + q̇Δt
    assert np.allclose(true[1:], executed, atol=1e-12)
    # what it changes is the controller's view: its commands, and the camera twist they make
    assert not np.allclose(result.joint_commands[0], exp1.joint_commands[0])
    assert result.metrics['max_twist_mismatch'] > 0.0 == exp1.metrics['max_twist_mismatch']
    assert result.metrics['status'] == 'converged'


# ------------------------------------------------------------------------------------- latency
@pytest.mark.parametrize('overrides', list(MAIN_10A12F2))
def test_without_latency_the_arm_runs_as_on_main(overrides):
    result = simulate(load_scenario(EXP1, list(overrides)))
    steps, q_final, margin, path = MAIN_10A12F2[overrides]
    m = result.metrics
    assert m['status'] == 'converged' and m['steps'] == steps
    assert result.joint_positions[-1] == pytest.approx(q_final, rel=1e-12, abs=1e-15)
    assert m['min_bounds_margin_px'] == pytest.approx(margin, rel=1e-12)
    assert m['camera_path_m'] == pytest.approx(path, rel=1e-12)


def test_without_latency_each_tick_executes_its_own_command_exactly(exp1):
    q, qdot, u = exp1.joint_positions, exp1.joint_velocities, exp1.joint_commands
    assert np.array_equal(qdot[:-1], u)
    assert np.array_equal(q[1:], q[:-1] + u * 0.2)


def test_a_latency_of_one_tick_executes_the_previous_command_on_the_true_joints(session_joints):
    scenario = load_scenario(EXP1, ['latency_s=0.2'])
    result = simulate(scenario)
    q, qdot, u = result.joint_positions, result.joint_velocities, result.joint_commands
    assert result.metrics['status'] == 'converged'
    assert np.array_equal(qdot[0], np.zeros(5))                  # nothing was commanded before the run
    assert np.array_equal(qdot[1:len(u)], u[:-1])                # over tick k: the command of tick k-1
    assert np.array_equal(q[1:], q[:-1] + qdot[:-1] * scenario.dt)
    # the session measured the TRUE joints at t_k: moved by the old command while the new one waited
    assert np.array_equal(np.array(session_joints), q[:len(session_joints)])
    assert np.any(u[1] != u[0]) and np.array_equal(q[2], q[1] + u[0] * scenario.dt)


def test_a_latency_of_one_and_a_half_ticks_executes_two_half_pieces_sampled_along(monkeypatch):
    samples = []
    original = simulator._Run._sample_margin
    monkeypatch.setattr(simulator._Run, '_sample_margin',
                        lambda self, T: samples.append(T) or original(self, T))
    scenario = load_scenario(EXP1, ['latency_s=0.3'])
    result = simulate(scenario)
    q, qdot, u = result.joint_positions, result.joint_velocities, result.joint_commands
    assert result.metrics['status'] == 'converged'
    k = np.arange(2, len(u))       # over tick k: command k-2 for 0.1 s, then command k-1 for 0.1 s
    assert np.allclose(qdot[k], 0.5 * (u[k - 2] + u[k - 1]), rtol=0, atol=1e-15)
    assert np.allclose(qdot[1], 0.5 * u[0], atol=1e-15) and np.array_equal(qdot[0], np.zeros(5))
    assert np.allclose(q[k + 1], q[k] + 0.1 * u[k - 2] + 0.1 * u[k - 1], rtol=0, atol=1e-14)
    assert not np.allclose(qdot[k], u[k - 1]) and not np.allclose(qdot[k], u[k - 2])
    # 5 + 5 samples of the continuous margin in every tick (and the start)
    assert len(samples) == 1 + simulator.MARGIN_SAMPLES * len(u)
    assert result.metrics['min_bounds_margin_px'] > 0.0


def test_a_latency_on_the_lagging_saturated_drive_keeps_the_metrics_meaningful():
    """The 50 ms velocity loop saturating at the nominal accelerations, 1.5 ticks late: the executed
    accelerations stay within the limits, the commanded ones are judged as before, the run converges."""
    result = simulate(load_scenario(EXP1, [*DRIVE, 'latency_s=0.3']))
    m = result.metrics
    assert m['status'] == 'converged' and not m['joint_limits_violated']
    assert 0.0 < m['max_executed_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['max_joint_acceleration_ratio'] is not None and m['max_joint_speed_ratio'] <= 1.0
    mean = (result.joint_positions[1:] - result.joint_positions[:-1]) / 0.2
    assert np.allclose(result.joint_velocities[:-1], mean, atol=1e-12)     # the tick's mean executed q̇
