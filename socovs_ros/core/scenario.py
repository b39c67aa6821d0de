"""Scenario files: camera, target, desired and initial poses, noise, bounds and controller of one servo task.

Size: one file format, read field by field with a one-line error each; splitting it would split
the format's documentation.

`load_scenario(path, overrides)` reads the YAML format documented in docs/reproduction.md (and the
`robot:` section in docs/joint_space.md) and raises ConfigError with one line naming the field for
anything malformed. Poses are 4x4 `T_target_camera` (camera optical frame in the target frame);
rpy_deg = [roll, pitch, yaw], R = Rz(yaw)·Ry(pitch)·Rx(roll).

With a `robot:` section the camera is carried by an arm: `initial_joints` replaces the initial pose
(T_target_camera(t0) = T_base_target⁻¹ · T_base_camera(q0)), and the controller plans in joint space
unless `controller.space` is 'camera'. As `controller_camera` for the intrinsics, `robot.controller_hand_eye`
is the hand-eye the controller believes (default: `hand_eye`) and `robot.joint_offset_rad` the constant
error of its measured joints (measured = true + offset; default zeros).
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np
import yaml

from socovs_ros.core.camera import PinholeCamera, check_image_bounds
from socovs_ros.core.config_file import parse_yaml, read_yaml_mapping
from socovs_ros.core.drive import Drive
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.joint_limits import acceleration_vector, load_joint_accelerations
from socovs_ros.core.pose import invert_transform, points_in_frame, transform_from_xyz_rpy_deg
from socovs_ros.core.robot import RobotModel, joint_margins
from socovs_ros.core.schema import ARRAY, CONTROLLER, check_value, nearest
from socovs_ros.core.servo import ControllerConfig
from socovs_ros.core.settings import build_settings
from socovs_ros.core.uncertainty import UNCERTAINTY_KEYS

TOP_LEVEL_KEYS = ('name', 'camera', 'controller_camera', 'target_points', 'desired_pose', 'initial_pose',
                  'initial_pose_in_desired', 'max_steps', 'noise_px', 'seed', 'controller', 'target',
                  'latency_s', 'robot')
CAMERA_KEYS = ('width', 'height', 'fx', 'fy', 'cx', 'cy', 'distortion')
BELIEF_KEYS = ('fx', 'fy', 'cx', 'cy', 'distortion')
#: The controller parameters (core.schema.CONTROLLER, same names, types and ranges) a scenario's
#: `controller:` section may set: the law, its rate, bounds, limits and convergence thresholds.
CONTROLLER_KEYS = ('method', 'rate_hz', 'lambda', 'gain', 'convergence_time_constant', 'alpha',
                   'feature_weight', 'depth_mode', 'pbvs_rotation', 'image_bounds', 'linear_velocity_limit',
                   'angular_velocity_limit', 'axis_mask', 'converged_feature_px', 'converged_position_m',
                   'converged_rotation_deg', 'space', 'joint_limit_margin', 'linear_acceleration_limit',
                   'angular_acceleration_limit') + \
    tuple(f'uncertainty_{key}' for key in UNCERTAINTY_KEYS)
#: Where a scenario's defaults differ from the node's: a simulated arm has no velocity limit unless given.
SIMULATION_DEFAULTS = {'linear_velocity_limit': None, 'angular_velocity_limit': None, 'max_latency_s': 0.0}
ROBOT_KEYS = ('model', 'base_link', 'tip_link', 'hand_eye', 'controller_hand_eye', 'target_in_base',
              'initial_joints', 'joint_offset_rad', 'joint_limits', 'time_constant_s',
              'saturate_acceleration')
POLARITIES = ('dark_on_light', 'light_on_dark')


@dataclass(frozen=True)
class Convergence:
    """A run has converged when every true (noise-free) error is below its threshold."""

    feature_px: float = 0.5       # largest distance of a point to its desired position
    position_m: float = 0.001
    rotation_deg: float = 0.1


@dataclass
class RobotSetup:
    """The arm of a scenario: its model (tool = the camera optical frame), the target and the start.

    `model` (with `hand_eye`) is the true arm: it moves the camera. `controller_model` (with
    `controller_hand_eye`) is what the controller and a camera-space driver believe, and they measure
    the joints as q + `joint_offset_rad` (`measured_joints`).
    """

    model: RobotModel                    # chain base_link -> tip_link · hand_eye
    model_path: str                      # as resolved (a file)
    T_base_target: np.ndarray            # 4x4, the target frame in base_link
    initial_joints: np.ndarray           # (n,) rad or m
    base_link: str = 'base_link'
    tip_link: str = 'tool0'
    hand_eye: np.ndarray = None          # 4x4 T_tip_camera (folded into `model`)
    #: joint_limits: the controller's acceleration limits ((joint, a_max), ...; core.joint_limits)
    joint_accelerations: Tuple[Tuple[str, float], ...] = ()
    drive: Drive = Drive()               # the true arm's velocity loop (core.drive); ideal by default
    controller_hand_eye: np.ndarray = None   # 4x4 the believed T_tip_camera (None: hand_eye)
    controller_model: RobotModel = None      # chain · controller_hand_eye (None: model)
    joint_offset_rad: np.ndarray = None      # (n,) measured - true joint positions (None: zeros)

    def __post_init__(self):
        if self.controller_model is None:
            self.controller_model, self.controller_hand_eye = self.model, self.hand_eye
        if self.joint_offset_rad is None:
            self.joint_offset_rad = np.zeros(self.model.n)

    def measured_joints(self, q) -> np.ndarray:
        """What the controller measures at the true joint positions q: q + joint_offset_rad."""
        return q + self.joint_offset_rad

    def camera_pose(self, q) -> np.ndarray:
        """T_target_camera at joint positions q."""
        return invert_transform(self.T_base_target) @ self.model.forward(q)


@dataclass
class Scenario:
    """One servo task, validated; `controller` carries dt, image bounds and velocity limits."""

    name: str
    camera: PinholeCamera                # the true camera
    controller_camera: PinholeCamera     # what the controller believes (equal to `camera` unless set)
    target_points: np.ndarray            # (n, 3) metres, target frame
    desired_pose: np.ndarray             # 4x4 T_target_camera*
    initial_pose: np.ndarray             # 4x4 T_target_camera(t0)
    dt: float
    max_steps: int
    noise_px: float
    seed: int
    image_bounds: Optional[Tuple[float, float, float, float]]
    controller: ControllerConfig
    convergence: Convergence
    target: Optional[dict] = None        # renderer hints (dot sizes, polarity), passed through
    latency_s: float = 0.0               # the true loop: a command acts from this long after its image
    robot: Optional[RobotSetup] = None   # the arm carrying the camera, if any
    parameters: Optional[dict] = None    # the controller parameters in force (node names; None: no limit)


def load_scenario(path, overrides: Sequence[str] = ()) -> Scenario:
    """Read a scenario YAML file and apply `key.sub=value` overrides (YAML scalars)."""
    path = Path(path)
    data = read_yaml_mapping(path, 'scenario file (camera, target_points, desired_pose, ...)')
    for override in overrides:
        apply_override(data, override)
    return scenario_from_dict(data, default_name=path.stem, base_dir=path.parent)


def apply_override(data: dict, override: str) -> None:
    """Set `a.b.c=value` in the nested mapping `data`; the value is parsed as a YAML scalar or list."""
    key, sep, raw = override.partition('=')
    if not sep or not key.strip():
        raise ConfigError(f'--set {override!r}: expected key=value, e.g. controller.lambda=0.95')
    try:
        value = parse_yaml(raw)
    except yaml.YAMLError:
        raise ConfigError(f'--set {override!r}: the value is not valid YAML') from None
    parts = key.strip().split('.')
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f'--set {override!r}: {".".join(parts[:i + 1])} is not a mapping')
        node = child
    node[parts[-1]] = value


def scenario_from_dict(data: dict, default_name: str = 'scenario', base_dir=None) -> Scenario:
    """Validate a parsed scenario mapping; ConfigError names the first bad field.

    `base_dir`: where a relative `robot.model` path is looked up (the scenario file's directory).
    """
    _reject_unknown(data, TOP_LEVEL_KEYS, '')
    name = data.get('name', default_name)
    if not isinstance(name, str) or not name:
        raise ConfigError(f'name: expected a non-empty string, got {name!r}')
    camera = _camera(_required(data, 'camera'))
    controller_camera = _controller_camera(data.get('controller_camera'), camera)
    points = _target_points(_required(data, 'target_points'))
    desired_pose = _pose(_required(data, 'desired_pose'), 'desired_pose')
    robot = _robot(data['robot'], base_dir) if data.get('robot') is not None else None
    initial_pose = _initial_pose(data, desired_pose) if robot is None else _robot_start(data, robot)
    _check_in_view(points, desired_pose, camera, 'desired_pose')
    _check_in_view(points, initial_pose, camera, 'initial_pose')
    max_steps = _integer(data.get('max_steps', 3000), 'max_steps', minimum=1)
    noise_px = _number(data.get('noise_px', 0.0), 'noise_px', minimum=0.0)
    seed = _integer(data.get('seed', 0), 'seed', minimum=0)
    controller, parameters = _controller(data.get('controller', {}), robot)
    if controller.image_bounds is not None:
        check_image_bounds(controller.image_bounds, camera.width, camera.height, 'controller.image_bounds')
    convergence = Convergence(*(parameters[f'converged_{k}']
                                for k in ('feature_px', 'position_m', 'rotation_deg')))
    target = _target(data.get('target'), len(points))
    latency_s = _number(data.get('latency_s', 0.0), 'latency_s', minimum=0.0)
    return Scenario(name, camera, controller_camera, points, desired_pose, initial_pose, controller.dt,
                    max_steps, noise_px, seed, controller.image_bounds, controller, convergence, target,
                    latency_s, robot, parameters)


def _reject_unknown(mapping: dict, allowed, where: str) -> None:
    unknown = [str(k) for k in mapping if k not in allowed]
    if unknown:
        prefix = f'{where}: ' if where else ''
        raise ConfigError(f'{prefix}unknown key{"s" if len(unknown) > 1 else ""} {", ".join(unknown)} '
                          f'(expected {", ".join(allowed)})')


def _required(mapping: dict, key: str, where: str = ''):
    if key not in mapping or mapping[key] is None:
        raise ConfigError(f'{where}{key}: missing')
    return mapping[key]


def _mapping(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f'{where}: expected a mapping, got {value!r}')
    return value


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and bool(np.isfinite(value))


def _number(value, where: str, positive: bool = False, minimum: Optional[float] = None) -> float:
    if not _is_number(value):
        raise ConfigError(f'{where}: expected a number, got {value!r}')
    if positive and not value > 0:
        raise ConfigError(f'{where}: must be positive, got {value!r}')
    if minimum is not None and value < minimum:
        raise ConfigError(f'{where}: must be >= {minimum}, got {value!r}')
    return float(value)


def _integer(value, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f'{where}: expected an integer >= {minimum}, got {value!r}')
    return value


def _vector(value, length: int, where: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != length or not all(_is_number(v) for v in value):
        raise ConfigError(f'{where}: expected a list of {length} numbers, got {value!r}')
    return np.array(value, dtype=float)


def _camera(value) -> PinholeCamera:
    _reject_unknown(_mapping(value, 'camera'), CAMERA_KEYS, 'camera')
    return PinholeCamera.from_dict(value, 'camera')


def _controller_camera(value, camera: PinholeCamera) -> PinholeCamera:
    """The controller's belief: the true camera with some intrinsics replaced."""
    if value is None:
        return camera
    _reject_unknown(_mapping(value, 'controller_camera'), BELIEF_KEYS, 'controller_camera')
    merged = {'width': camera.width, 'height': camera.height, 'fx': camera.fx, 'fy': camera.fy,
              'cx': camera.cx, 'cy': camera.cy, 'distortion': list(camera.distortion)}
    merged.update(value)
    try:
        return PinholeCamera.from_dict(merged, 'controller_camera')
    except ConfigError as exc:  # PinholeCamera's own checks say 'camera:'
        message = str(exc)
        raise ConfigError(message if message.startswith('controller_camera')
                          else 'controller_' + message) from None


def _target_points(value) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f'target_points: expected a list of [x, y, z] points in metres, got {value!r}')
    points = np.array([_vector(p, 3, f'target_points[{i}]') for i, p in enumerate(value)]).reshape(-1, 3)
    if len(points) < 3:
        raise ConfigError(f'target_points: need at least 3 points, got {len(points)}')
    centred = points - points.mean(axis=0)
    singular_values = np.linalg.svd(centred, compute_uv=False)
    if singular_values[1] <= 1e-9 * max(1.0, singular_values[0]):
        raise ConfigError('target_points: the points are collinear (they must span a plane or a volume)')
    return points


def _pose(value, where: str) -> np.ndarray:
    value = _mapping(value, where)
    _reject_unknown(value, ('xyz', 'rpy_deg'), where)
    xyz = _vector(_required(value, 'xyz', f'{where}.'), 3, f'{where}.xyz')
    rpy = _vector(_required(value, 'rpy_deg', f'{where}.'), 3, f'{where}.rpy_deg')
    return transform_from_xyz_rpy_deg(xyz, rpy)


def _initial_pose(data: dict, desired_pose: np.ndarray) -> np.ndarray:
    """`initial_pose` in the target frame, or `initial_pose_in_desired` in the desired camera frame."""
    given = [k for k in ('initial_pose', 'initial_pose_in_desired') if data.get(k) is not None]
    if len(given) != 1:
        raise ConfigError('initial_pose: give exactly one of initial_pose (target frame) or '
                          f'initial_pose_in_desired (desired camera frame), got {len(given)}')
    pose = _pose(data[given[0]], given[0])
    return desired_pose @ pose if given[0] == 'initial_pose_in_desired' else pose


def _check_in_view(points: np.ndarray, T_target_camera: np.ndarray, camera: PinholeCamera,
                   where: str) -> None:
    """Every point in front of the camera and inside its image at that pose."""
    in_camera = points_in_frame(T_target_camera, points)
    behind = np.flatnonzero(in_camera[:, 2] <= 0.0)
    if behind.size:
        raise ConfigError(f'{where}: target point {behind[0]} is behind the camera '
                          f'(z = {in_camera[behind[0], 2]:.3f} m in the camera frame)')
    uv = camera.project(in_camera)
    outside = np.flatnonzero((uv[:, 0] < 0) | (uv[:, 0] > camera.width) | (uv[:, 1] < 0)
                             | (uv[:, 1] > camera.height))
    if outside.size:
        u, v = uv[outside[0]]
        raise ConfigError(f'{where}: target point {outside[0]} projects outside the '
                          f'{camera.width}x{camera.height} image at ({u:.1f}, {v:.1f}) px')


def _controller(value, robot) -> Tuple[ControllerConfig, dict]:
    """(config, parameters): the `controller:` section, the controller node's parameters by their names
    (core.schema.CONTROLLER's types and ranges, core.settings' rules), over the node's defaults and
    SIMULATION_DEFAULTS."""
    value = _mapping(value, 'controller')
    specs = {spec.name: spec for spec in CONTROLLER}
    for key in value:
        if key not in CONTROLLER_KEYS:
            why = 'a node parameter that a scenario does not set' if key in specs else \
                f'unknown key{nearest(str(key), CONTROLLER_KEYS)}'
            raise ConfigError(f'controller.{key}: {why} (expected {", ".join(CONTROLLER_KEYS)})')
    given = {key: check_value(specs[key], item, f'controller.{key}') for key, item in value.items()}
    space = given.get('space', 'camera' if robot is None else 'joint')
    if space == 'joint' and robot is None:
        raise ConfigError('controller.space: joint space needs a robot: section')
    defaults = {spec.name: [] if spec.default is ARRAY else spec.default for spec in CONTROLLER}
    parameters = {**defaults, **SIMULATION_DEFAULTS, **given, 'space': space}
    try:
        config = build_settings(parameters, 0, space).config
    except ConfigError as exc:
        raise ConfigError(f'controller.{exc}') from None
    if robot is not None:     # the controller knows the arm's acceleration limits and drives (robot:)
        config = config.replace(joint_accelerations=robot.joint_accelerations,
                                drive_lag_s=robot.drive.lag(config.dt))
    return config, parameters


def _robot(value, base_dir) -> RobotSetup:
    """The `robot:` section: model file, chain, hand-eye, target placement, start, margin."""
    value = _mapping(value, 'robot')
    _reject_unknown(value, ROBOT_KEYS, 'robot')
    links = []
    for key, default in (('base_link', 'base_link'), ('tip_link', 'tool0')):
        link = value.get(key, default)
        if not isinstance(link, str) or not link:
            raise ConfigError(f'robot.{key}: expected a link name, got {link!r}')
        links.append(link)
    model = _required(value, 'model', 'robot.')
    if not isinstance(model, str) or not model:
        raise ConfigError(f'robot.model: expected a URDF file path, got {model!r}')
    path = Path(model)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    try:
        chain = RobotModel.from_urdf(path, *links)
    except ConfigError as exc:
        raise ConfigError(f'robot.model: {exc}') from None
    hand_eye = _pose(value['hand_eye'], 'robot.hand_eye') if value.get('hand_eye') is not None else np.eye(4)
    believed = _pose(value['controller_hand_eye'], 'robot.controller_hand_eye') \
        if value.get('controller_hand_eye') is not None else None
    T_base_target = _pose(_required(value, 'target_in_base', 'robot.'), 'robot.target_in_base')
    q0 = _vector(_required(value, 'initial_joints', 'robot.'), chain.n, 'robot.initial_joints')
    outside = np.flatnonzero(joint_margins(chain, q0) < 0.0)
    if outside.size:
        joint = chain.joints[outside[0]]
        raise ConfigError(f'robot.initial_joints: {joint.name} = {q0[outside[0]]:g} is outside its range '
                          f'[{joint.lower:g}, {joint.upper:g}]')
    offset = _vector(value.get('joint_offset_rad', [0.0] * chain.n), chain.n, 'robot.joint_offset_rad')
    accelerations, drive = _drive(value, chain, base_dir)
    believed_model = None if believed is None else chain.with_tool(believed)
    return RobotSetup(chain.with_tool(hand_eye), str(path), T_base_target, q0, *links, hand_eye,
                      accelerations, drive, believed, believed_model, offset)


def _drive(value: dict, chain: RobotModel, base_dir):
    """robot.joint_limits (a ros2_control joint_limits file: the controller's acceleration limits),
    robot.time_constant_s and robot.saturate_acceleration (the true arm's drives, core.drive)."""
    accelerations = ()
    if value.get('joint_limits') is not None:
        path = Path(str(value['joint_limits']))
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        try:
            accelerations = load_joint_accelerations(path)
        except ConfigError as exc:
            raise ConfigError(f'robot.joint_limits: {exc}') from None
    tau = _number(value.get('time_constant_s', 0.0), 'robot.time_constant_s', minimum=0.0)
    saturate = value.get('saturate_acceleration', False)
    if not isinstance(saturate, bool):
        raise ConfigError(f'robot.saturate_acceleration: expected true or false, got {saturate!r}')
    if saturate and not accelerations:
        raise ConfigError('robot.saturate_acceleration: needs robot.joint_limits with acceleration limits')
    saturation = tuple(acceleration_vector(accelerations, chain.joint_names)) if saturate else ()
    return accelerations, Drive(tau, saturation)


def _robot_start(data: dict, robot: RobotSetup) -> np.ndarray:
    """The initial camera pose of an arm: from robot.initial_joints (initial_pose must be absent)."""
    given = [k for k in ('initial_pose', 'initial_pose_in_desired') if data.get(k) is not None]
    if given:
        raise ConfigError(f'{given[0]}: robot.initial_joints replaces it; give one of them')
    return robot.camera_pose(robot.initial_joints)


def _target(value, n_points: int) -> Optional[dict]:
    """Loose check of the renderer hints: dot size(s) in metres, polarity; other keys pass through."""
    if value is None:
        return None
    value = dict(_mapping(value, 'target'))
    if 'dot_diameter' in value:
        _number(value['dot_diameter'], 'target.dot_diameter', positive=True)
    if 'dot_diameters' in value:
        sizes = value['dot_diameters']
        if not isinstance(sizes, (list, tuple)) or len(sizes) != n_points or \
                not all(_is_number(s) and s > 0 for s in sizes):
            raise ConfigError(f'target.dot_diameters: expected {n_points} positive numbers (metres), '
                              f'got {sizes!r}')
    if 'polarity' in value and value['polarity'] not in POLARITIES:
        raise ConfigError(f'target.polarity: expected one of {", ".join(POLARITIES)}, '
                          f'got {value["polarity"]!r}')
    return value
