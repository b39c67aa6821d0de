"""The servo loop's settings: the controller config and the loop's own rules, built from parameter values.

`build_settings(values, n_points, space)` turns the controller node's parameter values (name -> plain
Python value, as in config/*.yaml) into `Settings`, and raises ConfigError naming the first bad one.
Every rule that ties keys together lives here: λ / gain against convergence_time_constant, the
latency cap against the rate, the uncertainty bounds, the goal parameters' shapes.
"""
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.joint_limits import load_joint_accelerations
from socovs_ros.core.plausibility import JointStateLimits, PlausibilityLimits
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.core.robust_soco import HISTORY as LATENCY_HISTORY
from socovs_ros.core.servo import ControllerConfig
from socovs_ros.core.supervisor import ConvergenceThresholds
from socovs_ros.core.uncertainty import UNCERTAINTY_KEYS, Uncertainty


@dataclass
class Settings:
    """The validated parameters: the controller config and everything the servo session itself uses."""

    config: ControllerConfig
    rate_hz: float
    tick_on_features: bool
    feature_timeout: float
    thresholds: ConvergenceThresholds
    plausibility: PlausibilityLimits
    latency_compensation: bool
    max_latency_s: float
    command_latency_s: float            # uncertainty_latency_s: the command's delay beyond the feature age
    joint_state_timeout: float
    fallback_to_ibvs: bool
    desired_pose: Optional[np.ndarray]      # 4x4, or None: the scenario's
    desired_features: Optional[np.ndarray]  # (n, 2), or None: projected
    joints: JointStateLimits = JointStateLimits()

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


def build_settings(values: dict, n_points: int, space: str = 'camera') -> Settings:
    """Settings from parameter values; ConfigError names the first bad one (every rule checked, whichever
    of lambda/gain and convergence_time_constant is in use)."""
    dt = 1.0 / values['rate_hz']
    lam, gain = _rates(values, dt)
    alpha = values['alpha']
    if alpha < 0 and alpha != -1.0:
        raise ConfigError(f'alpha: must be >= 0, or -1 for automatic (eq. 5.1), got {alpha}')
    bounds = values['image_bounds']
    if bounds and len(bounds) != 4:
        raise ConfigError(f'image_bounds: expected [u_min, v_min, u_max, v_max] or [], got {bounds}')
    if len(values['axis_mask']) != 6:
        raise ConfigError(f'axis_mask: expected 6 booleans [vx, vy, vz, wx, wy, wz], '
                          f'got {values["axis_mask"]}')
    config = ControllerConfig().replace(
        method=values['method'], dt=dt, error_reduction_rate=lam, gain=gain,
        alpha=None if alpha < 0 else alpha, feature_weight=values['feature_weight'] or None,
        depth_mode=values['depth_mode'], pbvs_rotation=values['pbvs_rotation'],
        image_bounds=tuple(bounds) if bounds else None,
        linear_velocity_limit=values['linear_velocity_limit'],
        angular_velocity_limit=values['angular_velocity_limit'], axis_mask=tuple(values['axis_mask']),
        uncertainty=_uncertainty(values),
        space=space, joint_limit_margin=values['joint_limit_margin'],
        joint_accelerations=_joint_accelerations(values['joint_limits_file']),
        drive_lag_s=values['drive_lag_s'],
        linear_acceleration_limit=values['linear_acceleration_limit'] or None,
        angular_acceleration_limit=values['angular_acceleration_limit'] or None)
    if values['max_latency_s'] >= LATENCY_HISTORY * dt:
        raise ConfigError(f'max_latency_s: must be below {LATENCY_HISTORY} ticks of 1/rate_hz '
                          f'({LATENCY_HISTORY * dt:g} s), got {values["max_latency_s"]}')
    plausibility = PlausibilityLimits(values['image_margin_px'], values['min_separation_px'],
                                      values['max_reprojection_px'], tuple(values['working_range_m']))
    thresholds = ConvergenceThresholds(values['converged_feature_px'], values['converged_position_m'],
                                       values['converged_rotation_deg'])
    joints = JointStateLimits(values['joint_position_tolerance'], values['joint_rate_tolerance'],
                              tuple(values['max_joint_speed'] or ()))
    return Settings(config, values['rate_hz'], values['tick_on_features'], values['feature_timeout'],
                    thresholds, plausibility.validate(), values['latency_compensation'],
                    values['max_latency_s'], values['uncertainty_latency_s'], values['joint_state_timeout'],
                    values['fallback_to_ibvs'],
                    pose_parameter(values['desired_pose'], 'desired_pose'),
                    features_parameter(values['desired_features'], n_points), joints.validate())


def _uncertainty(values: dict) -> Optional[Uncertainty]:
    """Robust SOCO's bounds, or None when all are zero (nominal SOCO)."""
    u = Uncertainty(**{key: values[f'uncertainty_{key}'] for key in UNCERTAINTY_KEYS})
    return None if u.is_nominal else u


def _joint_accelerations(path: str):
    """joint_limits_file's acceleration limits (core.joint_limits); () for ''."""
    if not path:
        return ()
    try:
        return load_joint_accelerations(path)
    except ConfigError as exc:
        raise ConfigError(f'joint_limits_file: {exc}') from None


def live_change_problem(values: dict, changes: dict) -> str:
    """Why a live set cannot take effect ('' when it can): lambda or gain set while a
    convergence_time_constant > 0 replaces them (one rate knob at a time, never silently ignored)."""
    tau = changes.get('convergence_time_constant', values['convergence_time_constant'])
    ignored = [name for name in ('lambda', 'gain') if name in changes and changes[name] != values[name]]
    if ignored and tau > 0:
        return (f'{ignored[0]}: has no effect while convergence_time_constant is {tau:g} s (it sets λ and '
                'the gain); set convergence_time_constant to 0 in the same call to use it')
    return ''


def _rates(values: dict, dt: float):
    """(λ, gain) in use: lambda and gain, or those of convergence_time_constant τ > 0 (both checked)."""
    if not 0.0 < values['lambda'] < 1.0:
        raise ConfigError(f'lambda: must lie in (0, 1), got {values["lambda"]}')
    if not 0.0 < values['gain'] <= 1.0:
        raise ConfigError(f'gain: must lie in (0, 1], got {values["gain"]}')
    tau = values['convergence_time_constant']
    if tau <= 0:
        return values['lambda'], values['gain']
    lam, gain = math.exp(-dt / tau), -math.expm1(-dt / tau)
    if not 0.0 < lam < 1.0:
        raise ConfigError(f'convergence_time_constant: τ = {tau} s at rate_hz {values["rate_hz"]} gives '
                          f'λ = {lam!r}, not inside (0, 1)')
    return lam, gain


def features_parameter(value, n_points: int) -> Optional[np.ndarray]:
    """[u1, v1, u2, v2, ...] px as an (n, 2) array; None for unset or []."""
    if not value:
        return None
    if len(value) != 2 * n_points or not all(math.isfinite(v) for v in value):
        raise ConfigError(f'desired_features: expected {2 * n_points} numbers [u1, v1, ...] for the '
                          f'{n_points} target points, or [], got {len(value)}')
    return np.asarray(value, dtype=float).reshape(n_points, 2)


def pose_parameter(value, name: str) -> Optional[np.ndarray]:
    """[x, y, z, roll, pitch, yaw_deg] as a 4x4 transform; None for unset or []."""
    if not value:
        return None
    if len(value) != 6 or not all(math.isfinite(v) for v in value):
        raise ConfigError(f'{name}: expected [x, y, z, roll_deg, pitch_deg, yaw_deg] or [], got {value}')
    return transform_from_xyz_rpy_deg(value[:3], value[3:])


#: max_reprojection_px for a scenario whose controller believes other intrinsics than the true ones: the
#: best-fit pose of Cases 7 and 8 reprojects up to 32 px away, that of test_robust_cases' miscalibrated
#: corners up to 51 px; a contradicting pose (a swapped or lying one) is hundreds of px away.
MISCALIBRATED_REPROJECTION_PX = 80.0


#: The simulator's session aims at this fraction of the scenario's convergence thresholds: those judge the
#: TRUE state, which a loop on noisy (Cases 7, 8) or miscalibrated measurements only reaches with a margin
#: (at the full thresholds it held Case 8 converged 2.5x the position threshold away).
SIM_CONVERGENCE_MARGIN = 0.5


def scenario_settings(scenario, config: ControllerConfig, goal_pose: np.ndarray,
                      goal_features: np.ndarray) -> Settings:
    """The settings of the simulator's servo session for a scenario (core.scenario.Scenario): its
    controller, convergence thresholds and goal; a tick every Δt, features answered as they come.

    A deliberately miscalibrated belief (Cases 7, 8: fx -15%, fy +15%) fits no rigid pose exactly, so the
    consistency gate is widened to MISCALIBRATED_REPROJECTION_PX for such scenarios only (the ROS loop's
    parameters do the same).
    The working range reaches as far as the simulator's divergence rule (DIVERGENCE_FACTOR times the
    start distance): a run that retreats (IBVS on 180 degrees) ends diverged, not lost at 3 m."""
    from socovs_ros.core.simulator import DIVERGENCE_FACTOR
    dt = scenario.dt
    reprojection = (MISCALIBRATED_REPROJECTION_PX if scenario.controller_camera != scenario.camera
                    else PlausibilityLimits.max_reprojection_px)
    points = scenario.target_points
    start = np.linalg.norm(scenario.initial_pose[:3, 3] - points.mean(axis=0))
    extent = np.linalg.norm(points - points.mean(axis=0), axis=1).max()
    near = PlausibilityLimits.working_range_m[0]
    far = max(PlausibilityLimits.working_range_m[1], DIVERGENCE_FACTOR * start + extent)
    c = scenario.convergence
    uncertainty = config.uncertainty
    return Settings(config, 1.0 / dt, False, 2.0 * dt,
                    ConvergenceThresholds(*(SIM_CONVERGENCE_MARGIN * v for v in (c.feature_px, c.position_m,
                                                                                 c.rotation_deg))),
                    PlausibilityLimits(max_reprojection_px=reprojection,
                                       working_range_m=(near, float(far))).validate(), True,
                    (LATENCY_HISTORY - 1) * dt, 0.0 if uncertainty is None else uncertainty.latency_s,
                    2.0 * dt, False, goal_pose, goal_features)
