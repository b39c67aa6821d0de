"""The robot model (core.robot): URDF and DH chains, forward kinematics, the camera-frame Jacobian."""
import math
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.core.joint_limits import joint_box
from socovs_ros.core.robot import RobotModel, damped_least_squares, joint_margins

ROBOTS = Path(__file__).resolve().parents[1] / 'config' / 'robots'
A255 = ROBOTS / 'crs_a255.urdf'
UR5E = ROBOTS / 'ur5e.urdf'
HAND_EYE = transform_from_xyz_rpy_deg([0.01, -0.02, 0.05], [3.0, -4.0, 90.0])

# Universal Robots' published UR5e DH table (standard convention): a, d, alpha
UR5E_A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
UR5E_D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
UR5E_ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]


def dh_matrix(theta, d, a, alpha):
    """The textbook standard-DH link transform, written out (not built from elementary transforms)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


def ur5e_reference(q):
    T = np.eye(4)
    for qi, a, d, alpha in zip(q, UR5E_A, UR5E_D, UR5E_ALPHA):
        T = T @ dh_matrix(qi, d, a, alpha)
    return T


def a255_dh(convention='standard'):
    """The A255 model of crs_a255.urdf as a standard DH table (derived by hand from its zero pose)."""
    rows = [dict(a=0.0, alpha=-math.pi / 2, d=0.254, theta=0.0),
            dict(a=0.254, alpha=0.0, d=0.0, theta=-math.pi / 2),
            dict(a=0.254, alpha=0.0, d=0.0, theta=math.pi / 2),
            dict(a=0.0, alpha=math.pi / 2, d=0.0, theta=math.pi / 2),
            dict(a=0.0, alpha=0.0, d=0.0508, theta=0.0)]
    return RobotModel.from_dh(rows, convention)


def random_configurations(robot, count, seed):
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    upper = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    return rng.uniform(lower, upper, (count, robot.n))


def finite_difference_jacobian(robot, q, h=1e-6):
    """Columns [v; ω] in the tool frame from central differences of the forward kinematics."""
    T = robot.forward(q)
    inverse = np.linalg.inv(T)
    columns = []
    for i in range(robot.n):
        step = np.zeros(robot.n)
        step[i] = h
        D = inverse @ (robot.forward(q + step) - robot.forward(q - step)) / (2 * h)
        columns.append([D[0, 3], D[1, 3], D[2, 3], D[2, 1], D[0, 2], D[1, 0]])
    return np.array(columns).T


PRISMATIC_URDF = """<robot name="slider">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tip"/>
  <joint name="turn" type="continuous"><parent link="base"/><child link="a"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.1"/><axis xyz="0 0.6 0.8"/><limit velocity="2"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0 0.1 0.0" rpy="0 0.5 0"/><axis xyz="1 1 0"/>
    <limit lower="-0.2" upper="0.3" velocity="0.5"/></joint>
  <joint name="bolt" type="fixed"><parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.2" rpy="1 0 0"/></joint>
  <joint name="twist" type="revolute"><parent link="c"/><child link="tip"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/><axis xyz="-1 0 0"/><limit lower="-1" upper="1" velocity="3"/></joint>
</robot>"""


@pytest.mark.parametrize('robot', [RobotModel.from_urdf(A255, 'base_link', 'tool0').with_tool(HAND_EYE),
                                   RobotModel.from_urdf(UR5E, 'base_link', 'tool0').with_tool(HAND_EYE),
                                   RobotModel.from_urdf(PRISMATIC_URDF, 'base', 'tip')],
                         ids=['a255', 'ur5e', 'prismatic'])
def test_jacobian_matches_finite_differences_of_the_forward_kinematics(robot):
    for q in random_configurations(robot, 50, seed=1):
        T, J = robot.camera_jacobian(q)
        assert np.allclose(T, robot.forward(q))
        assert np.abs(J - finite_difference_jacobian(robot, q)).max() < 1e-8


@pytest.mark.parametrize('urdf, tip', [(A255, 'tool0'), (UR5E, 'tool0'), (PRISMATIC_URDF, 'tip')],
                         ids=['a255', 'ur5e', 'prismatic'])
def test_forward_kinematics_and_jacobian_match_pinocchio(urdf, tip):
    """An independent implementation: pinocchio's frame placement and LOCAL frame Jacobian ([v; ω] of
    the tool in the tool frame, our convention), with the hand-eye as an extra frame on the tip."""
    import pinocchio
    base = 'base' if tip == 'tip' else 'base_link'
    robot = RobotModel.from_urdf(urdf, base, tip).with_tool(HAND_EYE)
    if isinstance(urdf, str):   # urdfdom wants an effort; a continuous joint is (cos, sin) in pinocchio's q
        model = pinocchio.buildModelFromXML(urdf.replace('<limit ', '<limit effort="1" ').replace(
            'type="continuous"', 'type="revolute"')
            .replace('velocity="2"', 'lower="-4" upper="4" velocity="2"'))
    else:
        model = pinocchio.buildModelFromUrdf(str(urdf))
    parent = model.frames[model.getFrameId(tip)]
    camera = model.addFrame(pinocchio.Frame('camera', parent.parentJoint, model.getFrameId(tip),
                                            parent.placement * pinocchio.SE3(HAND_EYE),
                                            pinocchio.FrameType.OP_FRAME))
    data = model.createData()
    order = [model.joints[model.getJointId(name)].idx_q for name in robot.joint_names]
    assert sorted(order) == list(range(model.nq)) and model.nq == robot.n
    for q in random_configurations(robot, 200, seed=4):
        q_pin = np.empty(model.nq)
        q_pin[order] = q
        pinocchio.framesForwardKinematics(model, data, q_pin)
        J_pin = pinocchio.computeFrameJacobian(model, data, q_pin, camera, pinocchio.LOCAL)
        T, J = robot.camera_jacobian(q)
        assert np.abs(T - data.oMf[camera].homogeneous).max() < 1e-14
        assert np.abs(J - J_pin[:, order]).max() < 1e-14


def test_ur5e_urdf_matches_the_published_dh_closed_form():
    robot = RobotModel.from_urdf(UR5E, 'base_link', 'tool0')
    assert robot.joint_names[0] == 'shoulder_pan_joint' and robot.n == 6
    for q in random_configurations(robot, 100, seed=2):
        assert np.abs(robot.forward(q) - ur5e_reference(q)).max() < 1e-12
    # the zero pose, from the DH table by hand: (a2 + a3, -(d4 + d6), d1 - d5)
    assert np.allclose(robot.forward(np.zeros(6))[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)


def test_modified_dh_of_the_ur5e_equals_its_standard_dh():
    standard = RobotModel.from_dh([dict(a=a, d=d, alpha=al) for a, d, al in zip(UR5E_A, UR5E_D, UR5E_ALPHA)])
    # Craig's convention: row i carries a_{i-1}, alpha_{i-1}; the last link's a, alpha, d are the tool
    modified_rows = [dict(a=0.0 if i == 0 else UR5E_A[i - 1], alpha=0.0 if i == 0 else UR5E_ALPHA[i - 1],
                          d=UR5E_D[i]) for i in range(6)]
    modified = RobotModel.from_dh(modified_rows, 'modified')
    for q in random_configurations(standard, 50, seed=3):
        # the modified chain ends at frame 6 before the last Tx(a6)Rx(alpha6), which are zero for the UR5e
        assert np.abs(modified.forward(q) - standard.forward(q)).max() < 1e-12
        assert np.abs(standard.forward(q) - ur5e_reference(q)).max() < 1e-12


def test_a255_urdf_matches_its_dh_model():
    urdf = RobotModel.from_urdf(A255, 'base_link', 'tool0')
    dh = a255_dh()
    assert urdf.joint_names == ('waist', 'shoulder', 'elbow', 'wrist_pitch', 'tool_roll')
    assert urdf.velocity.tolist() == [3.67, 3.67, 3.67, 11.8, 23.6]
    for q in random_configurations(urdf, 100, seed=4):
        assert np.abs(urdf.forward(q) - dh.forward(q)).max() < 1e-12
    # zero pose: flange 0.254 + 0.0508 in front of the base at shoulder + upper-arm height
    assert np.allclose(urdf.forward(np.zeros(5))[:3, 3], [0.3048, 0.0, 0.508])


def test_a255_reach_is_the_published_559_mm():
    # A255 technical specifications: reach 559 mm [22 in], joint 1 axis to tool flange; the speeds of the
    # user guide's "Joint Speeds at 100% Program Speed" table
    a255 = RobotModel.from_urdf(ROBOTS / 'crs_a255.urdf', 'base_link', 'tool0')
    stretched = a255.forward([0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0])
    assert math.hypot(stretched[0, 3], stretched[1, 3]) == pytest.approx(0.559, abs=0.001)
    np.testing.assert_allclose(a255.velocity, [3.67, 3.67, 3.67, 11.8, 23.6])


def test_a_five_joint_camera_twist_is_confined_to_the_range_of_its_jacobian():
    """The A255's twists are a 5-dim subspace that contains ω_y only at special postures (issue 8)."""
    robot = RobotModel.from_urdf(A255, 'base_link', 'tool0')
    _, J = robot.camera_jacobian([0.3, 0.5, 0.4, 0.6, 0.2])
    assert np.linalg.matrix_rank(J, tol=1e-9) == 5
    omega_y = np.array([0, 0, 0, 0, 1.0, 0])
    residual = omega_y - J @ np.linalg.lstsq(J, omega_y, rcond=None)[0]
    assert np.linalg.norm(residual) > 1e-3     # a pure ω_y is not executable here


def test_damped_least_squares_is_the_pseudo_inverse_away_from_singularities():
    robot = RobotModel.from_urdf(UR5E, 'base_link', 'tool0')
    _, J = robot.camera_jacobian([0.1, -1.0, 1.2, -0.5, 1.1, 0.3])
    v = np.array([0.01, -0.02, 0.03, 0.1, -0.05, 0.02])
    assert np.allclose(damped_least_squares(J, v), np.linalg.solve(J, v), rtol=1e-5)


def test_joint_box_keeps_the_next_position_inside_the_margins():
    robot = RobotModel.from_urdf(A255, 'base_link', 'tool0')
    dt, margin = 0.1, 0.02
    for q in random_configurations(robot, 200, seed=5):
        lower, upper = map(np.array, joint_box(robot, q, dt, margin))
        assert np.all(lower <= upper) and np.all(upper <= robot.velocity) and np.all(-robot.velocity <= lower)
        inside = joint_margins(robot, q) >= margin
        for qdot in (lower, upper):
            margins = joint_margins(robot, q + qdot * dt)
            assert np.all(margins[inside] >= margin - 1e-12)


@pytest.mark.parametrize('urdf, message', [
    ('<robot name="r"><link name="a"/><link name="b"/>'
     '<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>',
     "URDF joint j: type 'floating' is not supported"),
    ('<robot name="r"><link name="a"/><link name="b"/>'
     '<joint name="j" type="planar"><parent link="a"/><child link="b"/></joint></robot>',
     "URDF joint j: type 'planar' is not supported"),
    ('<robot name="r"><link name="a"/>'
     '<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>',
     "URDF joint j: child link 'b' is not defined"),
    ('<robot name="r"><link name="a"/><link name="b"/>'
     '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>',
     'URDF joint j: limit: missing'),
    ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
     '<joint name="j1" type="fixed"><parent link="b"/><child link="c"/></joint>'
     '<joint name="j2" type="fixed"><parent link="c"/><child link="b"/></joint></robot>',
     'loop through link'),
    ('<robot name="r"><link name="a"/><link name="b"/>'
     '<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>'
     '<joint name="j2" type="fixed"><parent link="a"/><child link="b"/></joint></robot>',
     "link 'b' is the child of two joints"),
    ('<robot name="r"><link name="a"/><link name="b"/></robot>', "tip link 'b' is not below base link 'a'"),
    ('<robot name="r"><link name="a"/>', 'URDF: not well-formed XML'),
    ('<model/>', 'the root element is <model>'),
])
def test_broken_or_unsupported_urdf_is_one_clear_line(urdf, message):
    with pytest.raises(ConfigError, match=message) as info:
        RobotModel.from_urdf(urdf, 'a', 'b')
    assert '\n' not in str(info.value)


def test_missing_base_link_and_missing_file_are_named():
    with pytest.raises(ConfigError, match="link 'nowhere' is not defined"):
        RobotModel.from_urdf(A255, 'nowhere', 'tool0')
    with pytest.raises(ConfigError, match='robot model .*missing.urdf: cannot read it'):
        RobotModel.from_urdf('missing.urdf', 'base_link', 'tool0')


def test_dh_prismatic_joints_add_the_variable_to_d_in_both_conventions():
    """An R-P-R arm: standard DH against the textbook matrices with d + q, and its modified-DH table."""
    rows = [dict(a=0.1, alpha=math.pi / 2, d=0.2, theta=0.3),
            dict(a=0.0, alpha=-math.pi / 2, d=0.15, theta=-0.4, kind='prismatic', lower=0.0, upper=0.5),
            dict(a=0.05, alpha=0.0, d=0.0, theta=0.0)]
    standard = RobotModel.from_dh(rows)
    # Craig's table of the same arm: row i carries a_{i-1}, alpha_{i-1}; the last Tx(a3) becomes a tool
    shifted = [dict(rows[i], a=0.0 if i == 0 else rows[i - 1]['a'],
                    alpha=0.0 if i == 0 else rows[i - 1]['alpha']) for i in range(3)]
    modified = RobotModel.from_dh(shifted, 'modified').with_tool(dh_matrix(0.0, 0.0, 0.05, 0.0))
    assert standard.joints[1].kind == 'prismatic' and standard.upper[1] == 0.5
    for q in np.random.default_rng(6).uniform([-3, 0, -3], [3, 0.5, 3], (50, 3)):
        reference = dh_matrix(q[0] + 0.3, 0.2, 0.1, math.pi / 2) @ \
            dh_matrix(-0.4, 0.15 + q[1], 0.0, -math.pi / 2) @ dh_matrix(q[2], 0.0, 0.05, 0.0)
        assert np.abs(standard.forward(q) - reference).max() < 1e-12
        assert np.abs(modified.forward(q) - reference).max() < 1e-12
        assert np.abs(standard.camera_jacobian(q)[1] - finite_difference_jacobian(standard, q)).max() < 1e-8
