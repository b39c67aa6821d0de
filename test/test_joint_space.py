"""SOCO, IBVS and PBVS in joint space (a robot model carries the camera): exact small closed loops.

True projections, exact depths and camera pose, the joints integrated exactly (q + q̇Δt); the
simulator's joint-space runs are in test_joint_space_sim.py.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import invert_transform, points_in_frame, transform_from_xyz_rpy_deg
from socovs_ros.core.joint_limits import joint_box
from socovs_ros.core.robot import Joint, RobotModel, joint_margins
from socovs_ros.core.servo import CONTROL_STATUSES, ControllerConfig, ServoGoal, ServoMeasurement
from socovs_ros.core.soco import SocoController

ROBOTS = Path(__file__).resolve().parents[1] / 'config' / 'robots'
CAMERA = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
SQUARE = np.array([[0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0], [-0.015, 0.015, 0.0]])
HAND_EYE = transform_from_xyz_rpy_deg([0.0, 0.0, 0.05], [0.0, 0.0, 0.0])
A255 = RobotModel.from_urdf(ROBOTS / 'crs_a255.urdf', 'base_link', 'tool0').with_tool(HAND_EYE)
UR5E = RobotModel.from_urdf(ROBOTS / 'ur5e.urdf', 'base_link', 'tool0').with_tool(HAND_EYE)
#: desired arm poses: the A255 camera looking down in front of the base, the UR5e's somewhere generic
A255_GOAL = np.array([0.0, 0.75, 0.0, 0.8, 1.5708])
UR5E_GOAL = np.array([0.3, -1.2, 1.4, -1.7, -1.5, 0.4])
DESIRED = transform_from_xyz_rpy_deg([0.0, 0.0, 0.2], [180.0, 0.0, 0.0])   # camera 0.2 m above the target


class Arm:
    """A target placed so that the camera sees it from DESIRED at the goal joints, and an exact loop."""

    def __init__(self, robot, goal_joints):
        self.robot = robot
        self.T_base_target = robot.forward(goal_joints) @ invert_transform(DESIRED)

    def measure(self, q):
        T = invert_transform(self.T_base_target) @ self.robot.forward(q)
        in_camera = points_in_frame(T, SQUARE)
        return ServoMeasurement(CAMERA.project(in_camera), in_camera[:, 2], T, np.array(q, dtype=float))

    @staticmethod
    def goal():
        in_camera = points_in_frame(DESIRED, SQUARE)
        return ServoGoal(CAMERA.project(in_camera), in_camera[:, 2], DESIRED)

    def run(self, controller, q0, ticks=1500, tol_px=0.2):
        controller.set_goal(self.goal())
        q, samples, outputs = np.array(q0, dtype=float), [], []
        for _ in range(ticks):
            m = self.measure(q)
            samples.append(m)
            if np.abs(m.features_px - controller.goal.features_px).max() < tol_px:
                return samples, outputs, True
            out = controller.compute(m)
            outputs.append(out)
            if out.status != 'ok':
                return samples, outputs, False
            q = q + out.joint_velocities * controller.config.dt
        return samples, outputs, False


def joint_controller(method='soco', robot=A255, **changes):
    config = dict(dt=0.1, error_reduction_rate=0.95, space='joint', joint_limit_margin=0.02)
    config.update(changes)
    return make_controller(ControllerConfig(method=method, **config), CAMERA, robot)


@pytest.mark.parametrize('robot, goal, start_offset', [
    (A255, A255_GOAL, [0.02, -0.01, 0.005, -0.005, 0.5]),
    (UR5E, UR5E_GOAL, [0.01, 0.01, -0.01, 0.01, -0.01, 0.5]),
], ids=['a255', 'ur5e'])
def test_joint_space_soco_converges_and_the_cone_holds_for_the_motion_it_commands(robot, goal, start_offset):
    arm = Arm(robot, goal)
    controller = joint_controller(robot=robot, image_bounds=(10.0, 10.0, 630.0, 470.0))
    samples, outputs, converged = arm.run(controller, goal + np.array(start_offset))
    assert converged and {out.status for out in outputs} == {'ok'}
    lam = controller.config.error_reduction_rate
    for m, out in zip(samples, outputs):
        _, J = robot.camera_jacobian(m.joint_positions)
        assert np.allclose(out.twist, J @ out.joint_velocities, atol=1e-15)   # the twist it produces
        lower, upper = joint_box(robot, m.joint_positions, controller.config.dt, 0.02)
        assert np.all(out.joint_velocities >= lower) and np.all(out.joint_velocities <= upper)
        assert controller.error_cone_ratio(m, out.twist) <= lam + 1e-6        # (3.17) for J q̇
    features = np.array([m.features_px for m in samples])
    assert features[..., 0].min() >= 10.0 and features[..., 0].max() <= 630.0
    assert features[..., 1].min() >= 10.0 and features[..., 1].max() <= 470.0
    assert min(joint_margins(robot, m.joint_positions).min() for m in samples) >= 0.02 - 1e-12


@pytest.mark.parametrize('method', ['ibvs', 'pbvs'])
def test_ibvs_and_pbvs_in_joint_space_converge_through_damped_least_squares(method):
    arm = Arm(A255, A255_GOAL)
    controller = joint_controller(method, gain=0.1)
    samples, outputs, converged = arm.run(controller, A255_GOAL + [0.01, -0.01, 0.015, 0.01, 0.4])
    assert converged and {out.status for out in outputs} == {'ok'}
    for m, out in zip(samples, outputs):
        assert np.all(np.abs(out.joint_velocities) <= A255.velocity)


def test_the_joint_box_holds_a_joint_at_its_limit_less_the_margin():
    """The shoulder starts 0.05 rad above its lower limit, the goal beyond it: SOCO stops at the margin."""
    lower = A255.lower[1]
    arm = Arm(A255, np.array([0.0, lower - 0.2, 0.5, 1.2, 1.5708]))   # the goal needs the shoulder 0.2 below
    controller = joint_controller()
    samples, outputs, _ = arm.run(controller, [0.0, lower + 0.05, 0.5, 1.2, 1.5708], ticks=300)
    shoulder = np.array([m.joint_positions[1] for m in samples])
    assert shoulder.min() >= lower + 0.02 - 1e-12
    assert shoulder.min() < lower + 0.021              # it went to the margin and stayed there
    assert all(out.status == 'ok' for out in outputs[:-1])   # reduced rates until no decrease is left
    assert outputs[-1].status in ('infeasible', 'joint_limit')


def test_at_a_joint_limit_soco_commands_the_fastest_feasible_decrease_and_says_so():
    """Issue #9 in joint space: when λ cannot be met inside the joint box, the tick is 'ok' with the
    fastest decrease feasible inside it (not 'joint_limit'), the box is held, and that decrease is the
    fastest: nominal SOCO's own program with a fixed λ is feasible 0.002 above it, not 0.002 below."""
    lower = A255.lower[1]
    arm = Arm(A255, np.array([0.0, lower - 0.2, 0.5, 1.2, 1.5708]))   # the goal needs the shoulder 0.2 below
    controller = joint_controller()
    samples, outputs, _ = arm.run(controller, [0.0, lower + 0.05, 0.5, 1.2, 1.5708], ticks=300)
    reduced = [(m, out) for m, out in zip(samples, outputs) if out.status == 'ok' and out.reduced_rate]
    assert len(reduced) >= 3 and 'reduced rate' in reduced[0][1].reason
    for m, out in reduced:
        box = joint_box(A255, m.joint_positions, controller.config.dt, 0.02)
        assert np.all(out.joint_velocities >= box[0]) and np.all(out.joint_velocities <= box[1])
        assert 0.95 < out.achieved_rate < 1.0
        assert controller.error_cone_ratio(m, out.twist) <= out.achieved_rate + 1e-6
    m, out = reduced[0]
    for rate, feasible in ((out.achieved_rate + 2e-3, True), (out.achieved_rate - 2e-3, False)):
        nominal = SocoController(controller.config.replace(error_reduction_rate=rate), CAMERA, A255)
        nominal.set_goal(arm.goal())
        assert (nominal.compute(m).status == 'ok') == feasible, rate


def test_ibvs_stops_with_joint_limit_before_a_joint_passes_its_range():
    lower = A255.lower[1]
    arm = Arm(A255, np.array([0.0, lower - 0.2, 0.5, 1.2, 1.5708]))
    controller = joint_controller('ibvs', gain=0.1)
    samples, outputs, converged = arm.run(controller, [0.0, lower + 0.05, 0.5, 1.2, 1.5708], ticks=300)
    assert not converged and outputs[-1].status == 'joint_limit' and 'shoulder' in outputs[-1].reason
    assert np.all(outputs[-1].joint_velocities == 0.0) and np.all(outputs[-1].twist == 0.0)
    assert min(joint_margins(A255, m.joint_positions).min() for m in samples) >= 0.02 - 1e-12


def test_no_feasible_motion_with_every_joint_pinned_is_joint_limit_with_a_zero_command():
    q = A255_GOAL + [0.05, -0.05, 0.05, 0.05, 0.3]
    joints = [Joint(j.name, j.kind, qi - 0.01, qi + 0.01, j.velocity) for j, qi in zip(A255.joints, q)]
    pinned = RobotModel(joints, A255.origins, 'pinned')
    controller = joint_controller(robot=pinned, joint_limit_margin=0.01)
    controller.set_goal(Arm(pinned, A255_GOAL).goal())
    out = controller.compute(Arm(pinned, A255_GOAL).measure(q))
    assert out.status == 'joint_limit' and 'at their limit' in out.reason
    assert out.joint_velocities.tolist() == [0.0] * 5 and out.twist.tolist() == [0.0] * 6


def test_a_singular_jacobian_stops_with_a_zero_command_never_nan():
    arm = Arm(A255, A255_GOAL)
    stretched = np.array([0.0, 0.3, -math.pi / 2, 0.0, 0.0])    # forearm in line with the upper arm
    assert np.linalg.svd(A255.camera_jacobian(stretched)[1], compute_uv=False)[-1] < 1e-12
    for method in ('soco', 'ibvs', 'pbvs'):
        controller = joint_controller(method)
        controller.set_goal(arm.goal())
        m = arm.measure(A255_GOAL + 0.05)
        m.joint_positions = stretched
        out = controller.compute(m)
        assert out.status == 'singular_jacobian' and 'singular' in out.reason
        assert out.joint_velocities.tolist() == [0.0] * 5 and np.all(np.isfinite(out.twist))


@pytest.mark.parametrize('joints, message', [
    (None, 'joint_positions: missing'),
    ([0.1, 0.2], 'joint_positions: expected 5 values'),
    ([0.1, float('nan'), 0.0, 0.0, 0.0], 'joint_positions: contains NaN'),
    ('five', 'joint_positions: not numeric'),
])
def test_bad_joint_positions_are_bad_input_with_a_zero_command(joints, message):
    arm = Arm(A255, A255_GOAL)
    controller = joint_controller()
    controller.set_goal(arm.goal())
    m = arm.measure(A255_GOAL + 0.05)
    m.joint_positions = joints
    out = controller.compute(m)
    assert out.status == 'bad_input' and message in out.reason
    assert out.joint_velocities.tolist() == [0.0] * 5


def test_the_camera_velocity_box_holds_on_the_twist_the_joints_produce():
    arm = Arm(A255, A255_GOAL)
    controller = joint_controller(linear_velocity_limit=0.003, angular_velocity_limit=0.045,
                                  error_reduction_rate=0.99)
    start = A255_GOAL + [0.02, -0.01, 0.005, -0.005, 0.5]
    samples, outputs, converged = arm.run(controller, start, ticks=3000)
    assert converged and {out.status for out in outputs} == {'ok'}
    twists = np.array([out.twist for out in outputs])
    assert np.abs(twists[:, :3]).max() <= 0.003 + 1e-12 and np.abs(twists[:, 3:]).max() <= 0.045 + 1e-12
    # the limits were reached: the rows on J q̇ were used
    assert np.abs(twists[:, :3]).max() > 0.0029 and np.abs(twists[:, 3:]).max() > 0.0449


def test_joint_space_needs_a_robot_and_statuses_are_declared():
    with pytest.raises(ConfigError, match='space: joint space needs a robot model'):
        make_controller(ControllerConfig(space='joint'), CAMERA)
    controller = make_controller(ControllerConfig(), CAMERA)
    with pytest.raises(ConfigError, match='space: joint space needs a robot model'):
        controller.update_config(ControllerConfig(space='joint'))
    with pytest.raises(ConfigError, match='space: expected one of camera, joint'):
        ControllerConfig(space='cartesian').validate()
    with pytest.raises(ConfigError, match='joint_limit_margin: must be >= 0'):
        ControllerConfig(joint_limit_margin=-0.1).validate()
    assert {'singular_jacobian', 'joint_limit'} <= set(CONTROL_STATUSES)


def test_camera_space_with_a_robot_model_is_unchanged():
    """A robot given but space 'camera': the controller plans the masked twist as without one."""
    arm = Arm(A255, A255_GOAL)
    config = ControllerConfig(dt=0.1, error_reduction_rate=0.95,
                              axis_mask=(True, True, True, True, False, True))
    with_robot, without = make_controller(config, CAMERA, A255), make_controller(config, CAMERA)
    m = arm.measure(A255_GOAL + 0.05)
    for controller in (with_robot, without):
        controller.set_goal(arm.goal())
    a, b = with_robot.compute(m), without.compute(m)
    assert a.joint_velocities is None and a.twist[4] == 0.0 and np.array_equal(a.twist, b.twist)


def test_the_start_images_of_these_loops_are_inside_the_bounds():
    """Guards the loops above: they must start with every point inside the 10..630 x 10..470 px bounds."""
    for robot, goal, offset in ((A255, A255_GOAL, [0.02, -0.01, 0.005, -0.005, 0.5]),
                                (UR5E, UR5E_GOAL, [0.01, 0.01, -0.01, 0.01, -0.01, 0.5])):
        uv = Arm(robot, goal).measure(goal + np.array(offset)).features_px
        assert uv.min(axis=0).tolist() > [10.0, 10.0] and (uv.max(axis=0) < [630.0, 470.0]).all()


def test_infeasible_for_lack_of_range_is_not_blamed_on_a_joint_limit():
    """The error along the twist the 5-DOF arm cannot make (about ω_y here): λ = 0.3 cannot be met with
    or without the limits, so the status stays 'infeasible' although a joint sits at its limit."""
    q = A255_GOAL.copy()
    joints = list(A255.joints)
    joints[0] = Joint('waist', 'revolute', q[0] - 0.02, q[0] + 0.02, joints[0].velocity)   # at the margin
    narrow = RobotModel(joints, A255.origins, 'narrow')
    arm = Arm(narrow, A255_GOAL)
    controller = joint_controller(robot=narrow, error_reduction_rate=0.3)
    controller.set_goal(arm.goal())
    m = arm.measure(q)
    m.camera_pose = m.camera_pose @ transform_from_xyz_rpy_deg([0.0, 0.0, 0.0], [0.0, 3.0, 0.0])
    out = controller.compute(m)
    assert out.status == 'infeasible', out.reason
    assert joint_box(narrow, q, 0.1, 0.02)[1][0] == 0.0          # the waist is pinned


def test_a_redundant_seven_joint_arm_converges_too():
    """The UR5e's DH table with one more joint (parallel to the elbow): the null space of J is free."""
    table = [dict(a=a, d=d, alpha=alpha, lower=-6.28, upper=6.28, velocity=3.14) for a, d, alpha in
             ((0.0, 0.1625, math.pi / 2), (-0.425, 0.0, 0.0), (-0.3922, 0.0, 0.0), (0.0, 0.0, 0.0),
              (0.0, 0.1333, math.pi / 2), (0.0, 0.0997, -math.pi / 2), (0.0, 0.0996, 0.0))]
    robot = RobotModel.from_dh(table).with_tool(HAND_EYE)
    goal = np.array([0.3, -1.2, 1.4, 0.1, -1.7, -1.5, 0.4])
    controller = joint_controller(robot=robot)
    start = goal + [0.01, 0.01, -0.01, 0.01, 0.01, -0.01, 0.5]
    samples, outputs, converged = Arm(robot, goal).run(controller, start)
    assert converged and {out.status for out in outputs} == {'ok'}
    assert max(np.abs(out.joint_velocities).max() for out in outputs) < 1.0


def test_a_latency_and_a_committed_drift_hold_the_position_limits_over_the_whole_motion():
    # the same tick with the command held 0.1 s beyond Δt: q + q̇ (Δt + delay) stays inside the margin;
    # with the arm still moving down 0.02 rad on the last command since q was measured, q + d + q̇Δt does
    robot = RobotModel.from_urdf(ROBOTS / 'crs_a255.urdf', 'base_link', 'tool0')
    q = np.array([0.0, robot.lower[1] + 0.05, -0.5, 0.5, 0.0])     # the shoulder 0.05 rad above its limit
    plain = joint_box(robot, q, 0.1, 0.02)
    delayed = joint_box(robot, q, 0.2, 0.02)
    assert plain[0][1] == pytest.approx(-0.3) and delayed[0][1] == pytest.approx(-0.15)
    controller = make_controller(ControllerConfig(space='joint', joint_limit_margin=0.02), CAMERA, robot)
    drift = (np.array([0.0, -0.02, 0.0, 0.0, 0.0]), np.array([0.01, 0.0, 0.0, 0.0, 0.0]))
    drifted = joint_box(robot, q, 0.1, 0.02, drift)
    assert drifted[0][1] == pytest.approx(-0.1) and drifted[1][1] == plain[1][1]
    assert drifted[1][0] == plain[1][0] and drifted[0][0] == plain[0][0]
    controller.set_latency(0.1, drift)
    assert controller.latency_s == 0.1 and controller.joint_drift is drift
    with pytest.raises(ConfigError, match='latency_s'):
        controller.set_latency(-1.0)
