"""The controller interface shared by SOCO, IBVS and PBVS, the simulator and the ROS nodes.

Units: features in (undistorted) pixels, depths in metres, poses as 4x4 transforms
`T_ref_camera` (camera optical frame in the reference frame, by default the target frame),
twists [v, ω] in the camera optical frame in m/s and rad/s; joint positions and velocities in the
robot model's joint order, rad (m for prismatic joints) and rad/s.
"""
import enum
from dataclasses import dataclass, field, replace
from typing import Optional, Tuple

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.interaction import DEPTH_MODES
from socovs_ros.core.uncertainty import Uncertainty

METHODS = ('soco', 'ibvs', 'pbvs')
PBVS_ROTATIONS = ('rpy', 'theta_u')
#: 'camera': the controller plans the camera twist; 'joint': the joint velocity of a robot model
SPACES = ('camera', 'joint')


class ControlStatus(enum.StrEnum):
    """Outcomes of one controller tick (the value is the name reported). Anything but OK comes with a zero
    twist (and zero joint velocity); SINGULAR_JACOBIAN and JOINT_LIMIT occur in joint space only."""

    OK = 'ok'
    SOLVER_FAILED = 'solver_failed'
    INFEASIBLE = 'infeasible'
    SINGULAR = 'singular'
    BAD_INPUT = 'bad_input'
    SINGULAR_JACOBIAN = 'singular_jacobian'
    JOINT_LIMIT = 'joint_limit'


CONTROL_STATUSES = tuple(ControlStatus)
AXIS_NAMES = ('vx', 'vy', 'vz', 'wx', 'wy', 'wz')


@dataclass(frozen=True)
class ControllerConfig:
    """Everything a controller needs besides the camera and the goal; `validate()` names bad fields."""

    method: str = 'soco'
    dt: float = 0.1                          # Δt_k of (3.18)-(3.19), seconds
    error_reduction_rate: float = 0.99       # λ of (3.17)
    alpha: Optional[float] = None            # α of (3.16); None: eq. (5.1) at the first tick
    gain: float = 0.125                      # IBVS / PBVS gain
    feature_weight: Optional[float] = None   # weight of e_s in (3.17); None: 1/f (normalised coords)
    depth_mode: str = 'current'              # depth (and features) used to build L
    image_bounds: Optional[Tuple[float, float, float, float]] = None  # (u_min, v_min, u_max, v_max), px
    linear_velocity_limit: Optional[float] = None    # per axis, m/s
    angular_velocity_limit: Optional[float] = None   # per axis, rad/s
    axis_mask: Tuple[bool, ...] = (True,) * 6        # False: that twist axis stays exactly zero
    pbvs_rotation: str = 'rpy'               # PBVS rotation error: roll-pitch-yaw (eq. 2.4) or θu
    space: str = 'camera'                    # plan the camera twist, or the joint velocity (a robot model)
    joint_limit_margin: float = 0.0          # joint space: q_lo + margin ≤ q + q̇Δt ≤ q_hi - margin (rad, m)
    uncertainty: Optional[Uncertainty] = None   # robust SOCO's bounds (core.robust_soco); None: nominal
    #: joint space: ((joint, a_max), ...) rad/s² (core.joint_limits); a joint not named has no limit
    joint_accelerations: Tuple[Tuple[str, float], ...] = ()
    drive_lag_s: float = 0.0                 # joint space: the arm's drives still travel this times q̇ (s)
    linear_acceleration_limit: Optional[float] = None    # camera space: per axis |Δv|/Δt bound, m/s²
    angular_acceleration_limit: Optional[float] = None   # camera space: per axis |Δω|/Δt bound, rad/s²

    def replace(self, **changes) -> 'ControllerConfig':
        """A validated copy with some fields changed."""
        return replace(self, **changes).validate()

    def validate(self) -> 'ControllerConfig':
        if self.method not in METHODS:
            raise ConfigError(f'method: expected one of {", ".join(METHODS)}, got {self.method!r}')
        _positive('dt', self.dt)
        if not (_is_number(self.error_reduction_rate) and 0.0 < self.error_reduction_rate < 1.0):
            raise ConfigError(f'lambda: must lie in (0, 1), got {self.error_reduction_rate!r}')
        if self.alpha is not None and not (_is_number(self.alpha) and self.alpha >= 0.0):
            raise ConfigError(f'alpha: must be >= 0 or auto, got {self.alpha!r}')
        _positive('gain', self.gain)
        if self.feature_weight is not None:
            _positive('feature_weight', self.feature_weight)
        if self.depth_mode not in DEPTH_MODES:
            raise ConfigError(f'depth_mode: expected one of {", ".join(DEPTH_MODES)}, '
                              f'got {self.depth_mode!r}')
        if self.image_bounds is not None:
            b = self.image_bounds
            if len(b) != 4 or not all(_is_number(v) for v in b):
                raise ConfigError('image_bounds: expected 4 numbers (u_min, v_min, u_max, v_max)')
            if not (b[0] < b[2] and b[1] < b[3]):
                raise ConfigError(f'image_bounds: min must be below max, got {tuple(b)}')
        for name in ('linear_velocity_limit', 'angular_velocity_limit', 'linear_acceleration_limit',
                     'angular_acceleration_limit'):
            value = getattr(self, name)
            if value is not None:
                _positive(name, value)
        if len(self.axis_mask) != 6 or not any(self.axis_mask):
            raise ConfigError('axis_mask: expected 6 flags [vx, vy, vz, wx, wy, wz] with at least one true')
        if self.space not in SPACES:
            raise ConfigError(f'space: expected one of {", ".join(SPACES)}, got {self.space!r}')
        if not (_is_number(self.joint_limit_margin) and self.joint_limit_margin >= 0.0):
            raise ConfigError(f'joint_limit_margin: must be >= 0, got {self.joint_limit_margin!r}')
        if not (_is_number(self.drive_lag_s) and 0.0 <= self.drive_lag_s < np.inf):
            raise ConfigError(f'drive_lag_s: must be a finite number >= 0, got {self.drive_lag_s!r}')
        for joint, value in self.joint_accelerations:
            if not (_is_number(value) and 0.0 < value < np.inf):
                raise ConfigError(f'joint_accelerations: {joint}: must be a finite number > 0, got {value!r}')
        if self.pbvs_rotation not in PBVS_ROTATIONS:
            raise ConfigError(f'pbvs_rotation: expected one of {", ".join(PBVS_ROTATIONS)}, '
                              f'got {self.pbvs_rotation!r}')
        if self.uncertainty is not None:
            if not isinstance(self.uncertainty, Uncertainty):
                raise ConfigError('uncertainty: expected an Uncertainty, '
                                  f'got {type(self.uncertainty).__name__}')
            self.uncertainty.validate()
            if self.depth_mode == 'desired' and not self.uncertainty.is_nominal:
                raise ConfigError('uncertainty: robust SOCO needs the measured depths '
                                  '(depth_mode current or mean, not desired)')
            if self.space != 'joint' and self.uncertainty.joint_rad:
                raise ConfigError('uncertainty.joint_rad: bounds the joint-space program\'s Jacobian (space: '
                                  'joint); camera space does not use the joints')
        return self

    def velocity_box(self, masked: bool = True) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of the twist (3.23), masked axes pinned to 0 unless not `masked`; inf where
        unlimited."""
        lin = np.inf if self.linear_velocity_limit is None else self.linear_velocity_limit
        ang = np.inf if self.angular_velocity_limit is None else self.angular_velocity_limit
        upper = np.array([lin] * 3 + [ang] * 3) * 1.0
        if masked:
            upper[~np.asarray(self.axis_mask, dtype=bool)] = 0.0
        return -upper, upper

    def acceleration_step(self) -> Optional[np.ndarray]:
        """Camera space: the largest per-axis twist change in one tick, [a_lin]*3 + [a_ang]*3 times Δt (inf
        where unlimited); None without acceleration limits."""
        if self.linear_acceleration_limit is None and self.angular_acceleration_limit is None:
            return None
        lin, ang = (np.inf if a is None else a
                    for a in (self.linear_acceleration_limit, self.angular_acceleration_limit))
        return np.array([lin] * 3 + [ang] * 3) * self.dt


@dataclass
class ServoGoal:
    """The desired image s* and camera pose P*: what the servo drives towards."""

    features_px: np.ndarray      # (n, 2)
    depths_m: np.ndarray         # (n,)
    camera_pose: np.ndarray      # 4x4 T_ref_camera*


@dataclass
class ServoMeasurement:
    """What the controller knows at one tick: measured features, depth and pose estimates."""

    features_px: np.ndarray      # (n, 2)
    depths_m: np.ndarray         # (n,)
    camera_pose: np.ndarray      # 4x4 T_ref_camera
    joint_positions: Optional[np.ndarray] = None   # (joints,), joint space only


@dataclass
class ControlOutput:
    """One tick's result: a twist that respects the configured bounds, or a zero twist and why.

    In joint space `joint_velocities` is the command and `twist` the camera twist J(q) q̇ it produces.
    """

    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    status: ControlStatus = ControlStatus.OK
    reason: str = ''
    solve_time_us: float = 0.0
    iterations: int = 0
    joint_velocities: Optional[np.ndarray] = None
    reduced_rate: bool = False               # SOCO: λ could not be met, achieved_rate is the λ held
    achieved_rate: Optional[float] = None    # SOCO: the λ of (3.17) this tick guarantees

    @classmethod
    def stop(cls, status: str, reason: str, solve_time_us: float = 0.0) -> 'ControlOutput':
        """Zero twist with a status other than OK."""
        return cls(np.zeros(6), status, reason, solve_time_us, 0)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and bool(np.isfinite(value))


def _positive(name: str, value) -> None:
    if not (_is_number(value) and value > 0.0):
        raise ConfigError(f'{name}: must be a positive number, got {value!r}')
