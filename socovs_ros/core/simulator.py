"""Closed-loop simulation of a scenario: true camera, noisy features, pose estimate, controller, rigid motion.

Each tick the target is projected with the TRUE camera, uniform noise is added, and the controller sees
those features; its depths and pose come from a pose estimate of the noisy features through the
controller's BELIEVED intrinsics (teaching by showing: the goal s* is what the true camera sees at the
desired pose, and P*, Z* are estimated from s* the same way). The commanded twist moves the true camera
by exact rigid-body integration. Core code never imports cv2: the caller passes the pose estimator
(socovs_ros.vision.pose_estimation.estimate_pose).

The loop is the robot's: a core.session.ServoSession (the one visual_servo_controller wires to ROS) gets
every measurement and the joint positions stamped with the simulated clock and decides each tick, with
its plausibility gates, fallback, convergence hysteresis and latency policy (core.settings.
scenario_settings). A run ends converged when the TRUE state is within the scenario's thresholds, or
when the session has held the arm converged on its measurements for CONVERGED_HOLD_TICKS ticks (its
true errors are in the metrics: with a miscalibrated belief they may lie slightly above the thresholds
that the measured ones met), and stops when the session has been neither servoing nor converged for
MAX_FAILED_TICKS ticks in a row (status joint_limit, lost or solver_failed, with the session's reason).

The command answering the image of t_k acts on [t_k + latency_s, t_k+1 + latency_s) (core.uncertainty.
delay_pieces; zero before the run), in camera space and with an arm alike: a tick executes the pieces of
the commands acting in it, sampled along each.

With a robot (scenario.robot) the camera is the arm's tool: the joints are integrated through the true
arm's drives (core.drive; exactly q + q̇t for the ideal drive) and the camera pose is the forward
kinematics of the TRUE arm (robot.model, its hand_eye). The session gets the believed arm
(robot.controller_model, controller_hand_eye) and measures the true joints at t_k plus
robot.joint_offset_rad. In joint space the controller's q̇ is executed; in camera space its twist is
executed by damped least squares of the believed arm scaled into the joint speed box, as a driver or
MoveIt Servo would. A joint that passes its
range stops the run with 'joint_limit'. The metrics add min_joint_margin (signed, rad or m; negative:
violated), joint_limits_violated, max_joint_speed_ratio (largest |q̇|/limit), max_twist_mismatch (largest
‖planned - executed‖/‖planned‖ of the camera twist) and, for SOCO, the error cone (3.17) of the
EXECUTED twist in the controller's own linear model: error_cone_violations (ticks above λ +
core.metrics.CONE_SLACK) and max_error_cone_excess (largest ratio - λ).
"""
import enum
import math
from dataclasses import dataclass, field
from typing import Callable, List, Optional

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.joint_limits import acceleration_vector
from socovs_ros.core.metrics import (image_margins_px, joint_metrics, past_bounds_px, pose_errors,
                                     trajectory_metrics)
from socovs_ros.core.pose import integrate_twist, invert_transform, points_in_frame
from socovs_ros.core.robot import damped_least_squares, joint_margins, scale_into_box
from socovs_ros.core.scenario import Scenario
from socovs_ros.core.servo import METHODS, ControlStatus, ServoMeasurement
from socovs_ros.core.session import ServoSession
from socovs_ros.core.settings import scenario_settings
from socovs_ros.core.supervisor import ServoState
from socovs_ros.core.trajectory import Trajectory
from socovs_ros.core.uncertainty import delay_pieces
from socovs_ros.core.errors import ConfigError


class RunStatus(enum.StrEnum):
    """How a simulated run ended (the value is the name in --json and the sweeps)."""

    CONVERGED = 'converged'
    MAX_STEPS = 'max_steps'
    FEATURES_LOST = 'features_lost'
    BEHIND_CAMERA = 'behind_camera'
    DIVERGED = 'diverged'
    POSE_FAILED = 'pose_failed'
    SOLVER_FAILED = 'solver_failed'
    JOINT_LIMIT = 'joint_limit'
    LOST = 'lost'


STATUSES = tuple(RunStatus)
#: the camera has diverged when its distance to the target centroid exceeds this many times its start value
DIVERGENCE_FACTOR = 20.0
#: a tick that is not servoing holds the camera (zero command, as the ROS node does); this many in a row stop
#: the run
MAX_FAILED_TICKS = 5
#: the loop has converged when its session holds the arm converged this many ticks in a row (a noisy
#: measurement inside the thresholds alone is not enough: the next one leaves them and servoing resumes)
CONVERGED_HOLD_TICKS = 20
#: the true image points are sampled this many times inside every tick of executed motion
#: (min_bounds_margin_px: the continuous margin, not only the ticks' ends)
MARGIN_SAMPLES = 10

#: (points_px, target_points, camera, previous T_camera_target) -> PoseEstimate or None
PoseEstimator = Callable


@dataclass
class SimulationResult:
    """Outcome of one run; `metrics` holds trajectory_metrics plus status, steps, alpha and solve times."""

    status: str
    reason: str
    steps: int                       # controller ticks
    alpha: Optional[float]           # resolved α of eq. (5.1) (SOCO only)
    trajectory: Trajectory
    solve_times_us: np.ndarray
    control_statuses: List[str] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    joint_positions: Optional[np.ndarray] = None    # (N, n) with a robot, samples as the trajectory's
    joint_velocities: Optional[np.ndarray] = None   # (N, n) executed after each sample (last: 0)
    joint_commands: Optional[np.ndarray] = None     # (N - 1, n) the q̇ commanded at each tick


def undistort_pixels(camera: PinholeCamera, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Distorted pixels to undistorted pixels of the same camera (fixed-point inversion of plumb_bob)."""
    if not camera.has_distortion:
        return uv
    distorted = camera.pixel_to_normalized(uv)
    xy = distorted.copy()
    for _ in range(iterations):
        xy = xy + (distorted - camera.distort_normalized(xy))
    return camera.normalized_to_pixel(xy)


def converged(features_px, desired_features_px, T_target_camera, desired_pose, convergence) -> bool:
    """All thresholds of the scenario's `convergence` hold for this (true) state."""
    feature_error = np.linalg.norm(features_px - desired_features_px, axis=1).max()
    position, rotation = pose_errors(T_target_camera, desired_pose)
    return bool(feature_error <= convergence.feature_px and position <= convergence.position_m
                and rotation <= convergence.rotation_deg)


def run_scenario(scenario: Scenario, method: Optional[str] = None, *, pose_estimator: PoseEstimator,
                 progress: Optional[Callable[[int, int], None]] = None) -> SimulationResult:
    """Simulate `scenario` with its controller, or with `method` (soco | ibvs | pbvs) instead."""
    config = scenario.controller if method is None else scenario.controller.replace(method=method)
    if config.method not in METHODS:
        raise ConfigError(f'method: expected one of {", ".join(METHODS)}, got {config.method!r}')
    run = _Run(scenario, config, pose_estimator)
    for step in range(scenario.max_steps + 1):
        if run.stopped(step):
            break
        if step == scenario.max_steps or run.control(step):
            break
        run.execute(step)
        if progress is not None:
            progress(step + 1, scenario.max_steps)
    return run.result()


class _Run:
    """One simulated run: the true world (camera pose, joints) and the servo session that drives it."""

    def __init__(self, scenario: Scenario, config, pose_estimator: PoseEstimator):
        self.scenario, self.config, self.estimate_pose = scenario, config, pose_estimator
        self.rng = np.random.default_rng(scenario.seed)
        points = scenario.target_points
        self.desired_uv, _ = self.project(scenario.desired_pose)
        goal_uv = self.observe(self.desired_uv, 0.0)
        goal = pose_estimator(goal_uv, points, scenario.controller_camera, None)
        if _pose_failure(goal):
            raise ConfigError(f'desired_pose: the pose of the target cannot be estimated from the desired '
                              f'image ({_pose_failure(goal)})')
        self.previous = goal.T_camera_target
        robot = scenario.robot
        settings = scenario_settings(scenario, config, invert_transform(goal.T_camera_target), goal_uv)
        self.session = ServoSession(settings, points, space=config.space, enabled=True)
        self.session.set_camera(scenario.controller_camera)
        if config.space == 'joint':
            self.session.set_robot(robot.controller_model)   # the believed hand-eye
        self.q = None if robot is None else robot.initial_joints.copy()
        self.T = scenario.initial_pose.copy()
        self.start_distance = np.linalg.norm(self.T[:3, 3] - points.mean(axis=0))
        self.poses, self.features, self.twists, self.solve_times, self.statuses = [], [], [], [], []
        self.issued, self.joints, self.joint_speeds, self.mismatches, self.cone_ratios = [], [], [], [], []
        self.status, self.reason = RunStatus.MAX_STEPS, f'not converged after {scenario.max_steps} ticks'
        self.stopped_in_a_row = self.held_in_a_row = 0
        self.min_margin = math.inf
        self._sample_margin(self.T)
        n = 0 if robot is None else robot.model.n
        self.v = np.zeros(n)                 # the executed joint velocity (core.drive's state)
        self.commanded, self.sampled_joints, self.executed_changes = [], [], []

    def project(self, T_target_camera):
        """True pixels (with the true camera's distortion) and depths of the target points."""
        in_camera = points_in_frame(T_target_camera, self.scenario.target_points)
        if np.any(in_camera[:, 2] <= 0.0):
            return None, in_camera[:, 2]
        return self.scenario.camera.project(in_camera), in_camera[:, 2]

    def observe(self, uv_true, noise_px):
        """What the controller gets: noisy image points, undistorted with the believed camera."""
        noisy = uv_true + self.rng.uniform(-noise_px, noise_px, uv_true.shape) if noise_px > 0 else uv_true
        return undistort_pixels(self.scenario.controller_camera, noisy)

    def _stop(self, status: RunStatus, reason: str) -> bool:
        self.status, self.reason = status, reason
        return True

    def stopped(self, step: int) -> bool:
        """Record the true state of this sample; True (with the status) when the run ends at it."""
        uv, _ = self.project(self.T)
        if uv is None:
            return self._stop(RunStatus.BEHIND_CAMERA,
                              f'a target point went behind the camera at tick {step}')
        s, robot = self.scenario, self.scenario.robot
        self.poses.append(self.T)
        self.features.append(uv)
        self.twists.append(np.zeros(6))
        self.uv = uv
        if robot is not None:
            self.joints.append(self.q)
            self.joint_speeds.append(np.zeros(robot.model.n))
            margins = joint_margins(robot.model, self.q)
            if np.any(margins < 0.0):
                joint = robot.model.joint_names[int(np.argmin(margins))]
                return self._stop(RunStatus.JOINT_LIMIT, f'joint {joint} passed its range at tick {step}')
        width, height = s.camera.width, s.camera.height
        if np.any((uv[:, 0] < 0) | (uv[:, 0] > width) | (uv[:, 1] < 0) | (uv[:, 1] > height)):
            return self._stop(RunStatus.FEATURES_LOST,
                              f'a point left the {width}x{height} image at tick {step}')
        distance = np.linalg.norm(self.T[:3, 3] - s.target_points.mean(axis=0))
        if distance > DIVERGENCE_FACTOR * self.start_distance:
            return self._stop(RunStatus.DIVERGED,
                              f'the camera is over {DIVERGENCE_FACTOR:g}x its start distance away')
        if converged(uv, self.desired_uv, self.T, s.desired_pose, s.convergence):
            return self._stop(RunStatus.CONVERGED, f'all errors within the thresholds at tick {step}')
        return False

    def control(self, step: int) -> bool:
        """The session's tick on this sample's measurement; True (with the status) when the run ends."""
        s, t = self.scenario, step * self.scenario.dt
        measured = self.observe(self.uv, s.noise_px)
        estimate = self.estimate_pose(measured, s.target_points, s.controller_camera, self.previous)
        failure = _pose_failure(estimate)
        if failure:
            return self._stop(RunStatus.POSE_FAILED, f'pose estimation failed at tick {step}: {failure}')
        self.previous = estimate.T_camera_target
        self.session.measure(t, measured, estimate.T_camera_target, t)
        joints = None if self.q is None else s.robot.measured_joints(self.q)   # true at t_k + offset
        if joints is not None:
            self.session.joint_positions(t, joints, t)
        self.measurement = ServoMeasurement(measured, estimate.depths_m,
                                            invert_transform(estimate.T_camera_target), joints)
        self.decision = decision = self.session.tick(t)
        if decision.control_status:
            self.statuses.append(decision.control_status)
            self.solve_times.append(self.session.last.solve_time_us)
        self.held_in_a_row = self.held_in_a_row + 1 if decision.state == ServoState.CONVERGED else 0
        if self.held_in_a_row >= CONVERGED_HOLD_TICKS:
            return self._stop(RunStatus.CONVERGED, f'the loop held the arm converged on its measurements '
                                                   f'for {CONVERGED_HOLD_TICKS} ticks at tick {step}')
        holding = decision.state in (ServoState.SERVOING, ServoState.CONVERGED)
        self.stopped_in_a_row = 0 if holding else self.stopped_in_a_row + 1
        if self.stopped_in_a_row >= MAX_FAILED_TICKS:
            status = (RunStatus.JOINT_LIMIT if decision.control_status == ControlStatus.JOINT_LIMIT else
                      RunStatus.LOST if decision.state == ServoState.LOST else RunStatus.SOLVER_FAILED)
            return self._stop(status, f'{decision.state.value}: {decision.reason} at tick {step}')
        return False

    def execute(self, step: int) -> None:
        """Move the true world over [t_k, t_k+1) by the commands acting then (this tick's, issued at t_k,
        acts from t_k + latency_s: `_acting`)."""
        s, command = self.scenario, self.decision.command.values
        if s.robot is None:
            self.twists[-1] = np.asarray(command, dtype=float)
            for twist, seconds, samples in self._acting(step, self.twists[-1]):
                for _ in range(samples):          # the true points along the motion, not only at its end
                    self.T = integrate_twist(self.T, twist, seconds / samples)
                    self._sample_margin(self.T)
            return
        servoing = self.decision.state == ServoState.SERVOING
        planned = self.session.last.camera_twist if servoing else np.zeros(6)
        qdot = command if self.config.space == 'joint' else None
        u = _arm_command(s.robot, self.q, planned, qdot, self.mismatches)
        self.commanded.append(u)
        self.q, self.T = self._drive_arm(self.q, self._acting(step, u))
        controller = self.session.controller
        if servoing and self.decision.control_status == ControlStatus.OK:
            ratio = controller.error_cone_ratio(self.measurement, self.twists[-1])
            if ratio is not None:
                self.cone_ratios.append(ratio - self.config.error_reduction_rate)

    def _acting(self, step: int, command: np.ndarray) -> list:
        """[(command, seconds, samples), ...]: the pieces of [t_k, t_k+1), in order. Command j (issued at
        t_j) acts on [t_j + latency_s, t_j+1 + latency_s) (core.uncertainty.delay_pieces; zero before the
        run); each piece is sampled about MARGIN_SAMPLES times per Δt."""
        s = self.scenario
        self.issued.append(command)
        return [(self.issued[j] if j >= 0 else np.zeros_like(command), seconds,
                 max(1, math.ceil(MARGIN_SAMPLES * seconds / s.dt - 1e-9)))
                for j, seconds in delay_pieces(step, s.latency_s, s.dt, 0.0, s.dt)]

    def _drive_arm(self, q: np.ndarray, pieces: list):
        """Execute the pieces (`_acting`) of one tick on the true arm's drives (core.drive; exactly q + u t
        for the ideal drive), sampling the image margin, the joint margins and the executed acceleration
        `samples` times a piece; records the tick's mean executed q̇ and camera twist. (q after Δt, pose)."""
        robot, dt, drive = self.scenario.robot, self.scenario.dt, self.scenario.robot.drive
        position, velocity, mean = q, self.v, np.zeros(robot.model.n)
        for u, seconds, samples in pieces:
            start, h = position, seconds / samples
            for k in range(1, samples + 1):
                if drive.ideal:
                    position, moved = start + u * (k * seconds / samples), u
                else:
                    moved, step = drive.step(velocity.tolist(), u.tolist(), h)
                    moved, position = np.array(moved), position + np.array(step)
                self.executed_changes.append(np.abs(moved - velocity) / h)
                velocity = moved
                self.sampled_joints.append(position)
                self._sample_margin(robot.camera_pose(position))
            if drive.ideal:
                position, mean = start + u * seconds, mean + u * (seconds / dt)
        self.v = velocity
        mean = mean if drive.ideal else (position - q) / dt
        self.joint_speeds[-1], self.twists[-1] = mean, robot.model.camera_jacobian(q, pose=False)[1] @ mean
        return position, robot.camera_pose(position)

    def _sample_margin(self, T_target_camera) -> None:
        """The smallest signed distance of the true image points to the bounds (3.22), or the image
        borders without bounds, over every sample so far (negative: outside)."""
        uv, _ = self.project(T_target_camera)
        if uv is None:
            self.min_margin = -math.inf
            return
        bounds = self.scenario.image_bounds
        margin = -past_bounds_px(uv, bounds) if bounds is not None else \
            float(image_margins_px(uv, (self.scenario.camera.width, self.scenario.camera.height)).min())
        self.min_margin = min(self.min_margin, margin)

    def result(self) -> SimulationResult:
        s = self.scenario
        trajectory = Trajectory(times=np.arange(len(self.poses)) * s.dt, camera_poses=np.array(self.poses),
                                features_px=np.array(self.features), twists=np.array(self.twists),
                                desired_features_px=self.desired_uv, desired_pose=s.desired_pose,
                                target_points=s.target_points, image_size=(s.camera.width, s.camera.height),
                                image_bounds=s.image_bounds)
        alpha = self.session.controller.alpha if self.config.method == 'soco' else None
        solve_times = np.array(self.solve_times, dtype=float)
        result = SimulationResult(self.status, self.reason, len(self.statuses),
                                  None if alpha is None else float(alpha), trajectory, solve_times,
                                  self.statuses)
        result.metrics = {'name': s.name, 'method': self.config.method, 'status': self.status,
                          'reason': self.reason, 'steps': result.steps, 'alpha': result.alpha,
                          **trajectory_metrics(trajectory),
                          'min_bounds_margin_px': self.min_margin,
                          'solve_time_us_median': _percentile(solve_times, 50),
                          'solve_time_us_p99': _percentile(solve_times, 99)}
        if s.robot is not None:
            result.joint_positions = np.array(self.joints)
            result.joint_velocities = np.array(self.joint_speeds)
            result.joint_commands = np.array(self.commanded)
            motion = {'sampled': self.sampled_joints, 'commands': self.commanded, 'dt': s.dt,
                      'acceleration': acceleration_vector(s.robot.joint_accelerations,
                                                          s.robot.model.joint_names),
                      'changes': self.executed_changes}
            result.metrics.update(space=self.config.space, **joint_metrics(
                s.robot.model, result.joint_positions, result.joint_velocities, self.mismatches,
                self.cone_ratios, motion))
        return result


def _arm_command(robot, q, planned, qdot, mismatches) -> np.ndarray:
    """The joint velocity commanded this tick at the true joints q; records the mismatch of the camera
    twist it makes on the TRUE arm to the planned one.

    Joint space: the session's q̇. Camera space: its twist through damped least squares of the believed
    arm (robot.controller_model at the measured joints, as a driver has them), scaled into the speed
    box. A tick that is not servoing holds the arm (zero command).
    """
    J = robot.model.camera_jacobian(q, pose=False)[1]
    planned = np.asarray(planned, dtype=float)
    if qdot is not None:
        qdot = np.asarray(qdot, dtype=float)
    elif np.any(planned):
        believed = robot.controller_model.camera_jacobian(robot.measured_joints(q), pose=False)[1]
        qdot = scale_into_box(damped_least_squares(believed, planned), robot.model.velocity)
    else:
        qdot = np.zeros(robot.model.n)
    norm = float(np.linalg.norm(planned))
    if norm > 0.0:
        mismatches.append(float(np.linalg.norm(planned - J @ qdot)) / norm)
    return qdot


def _pose_failure(estimate) -> str:
    """Why a pose estimate is unusable ('' when it is usable): none, not finite, or failing the
    estimator's reprojection check (its `failure`)."""
    if estimate is None:
        return 'no pose'
    if not (np.all(np.isfinite(estimate.T_camera_target)) and np.all(np.isfinite(estimate.depths_m))):
        return 'pose not finite'
    return getattr(estimate, 'failure', '')


def _percentile(values: np.ndarray, q: float) -> Optional[float]:
    return float(np.percentile(values, q)) if values.size else None
