"""ServoSession: the servo loop of one arm without ROS, for the controller node and the simulator alike.

Size: one state (the loop of one arm) behind one set of events; its rules live in the modules it
calls (goals, settings, plausibility, clock, supervisor).

MoveIt Servo's split is the model: this is the Servo library, the node only converts messages,
parameters and clocks into these calls. The session owns the settings (core.settings), the controller
and its IBVS fallback, goal arbitration (core.goals), the plausibility gates of the measurements and
of the joint states (core.plausibility), the latency policy, the clock watch (core.clock) and the
supervisor (core.supervisor). Events go in as plain calls:
  check(settings) / apply(settings)      parameters (check raises ConfigError for a set that cannot apply)
  set_camera(camera)                     intrinsics (a new calibration rebuilds the controller)
  set_robot(model, joint_names)          joint space: the arm, fixed while enabled
  set_enabled(flag), capture_goal(now)
  measure(stamp, features, T_camera_target, now)   one image's features and target pose
  features(...), pose(...)                          the same two arriving apart (paired by stamp)
  joint_positions(stamp, q, now, publishers, sequence), reject(kind, reason), tracker_lost(stamp, reason)
and `tick(now) -> Decision` decides the state and the command (camera space: the twist, in the tool
frame with a hand-eye; joint space: q̇ in the model's order). Times are seconds of one clock: ROS time in
the node, simulated time in core.simulator. A clock that runs backwards, or forward by more than
feature_timeout + 2 ticks in one step, resets the loop to lost until data stamped after the jump arrive.
"""
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np

from socovs_ros.core.camera import PinholeCamera, check_image_bounds
from socovs_ros.core.clock import ClockWatch, age_problem
from socovs_ros.core.controllers import limit_twist
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.goals import GoalArbiter, same_goal
from socovs_ros.core.methods import make_controller
from socovs_ros.core.metrics import pose_errors
from socovs_ros.core.plausibility import JointStateGate, MeasurementGate
from socovs_ros.core.pose import invert_transform, transform_points, twist_adjoint
from socovs_ros.core.robot import RobotModel, scale_into_box
from socovs_ros.core.servo import ControlStatus, ServoMeasurement
from socovs_ros.core.settings import Settings
from socovs_ros.core.supervisor import Decision, ServoState, ServoSupervisor, TickInputs

#: Diagnostic levels (the values of diagnostic_msgs/DiagnosticStatus OK, WARN, ERROR).
OK, WARN, ERROR = 0, 1, 2
#: Joint commands remembered for the joint-state rate rule.
COMMAND_HISTORY = 64


@dataclass
class Measurement:
    """Features and the target pose of one image, and when the session got them."""

    stamp: float
    features_px: np.ndarray
    T_camera_target: np.ndarray
    received: float


@dataclass
class TickRecord:
    """What the last ticks computed, for the status report."""

    errors: Tuple[float, float, float, float] = (math.nan,) * 4
    solve_time_us: float = math.nan
    achieved_rate: float = math.nan
    latency_s: float = math.nan
    camera_twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    count: int = 0


class ServoSession:
    """One arm's servo loop (see the module docstring). `space` and `hand_eye` are fixed for its life."""

    def __init__(self, settings: Settings, target_points: np.ndarray, *, space: str = 'camera',
                 scenario_goal_pose: Optional[np.ndarray] = None, hand_eye: Optional[np.ndarray] = None,
                 enabled: bool = False):
        self.space, self.hand_eye, self.target_points = space, hand_eye, target_points
        self.goals = GoalArbiter(target_points, scenario_goal_pose)
        self.camera: Optional[PinholeCamera] = None
        self.robot: Optional[RobotModel] = None          # the arm with the camera as its tool
        self.controller = self.fallback = self.goal = self.measurement = self.joints = None
        self.goal_problem = self.model_fault = self.model_note = self.camera_problem = ''
        self.pending_model: Optional[RobotModel] = None
        self.enabled = bool(enabled)
        self.tracker_lost = None                          # (stamp, reason) of the newest 'lost' report
        self.rejected = {'measurement': '', 'joint_states': ''}
        self.clock, self.clock_jump = ClockWatch(), ''
        self.joint_gate: Optional[JointStateGate] = None
        self.commands = deque(maxlen=COMMAND_HISTORY)     # joint space: (time, q̇) of the commands sent
        self.last = TickRecord()
        self.changed = False                              # the last tick changed the state
        self._pending = {'features': None, 'pose': None}
        self.supervisor = ServoSupervisor(settings.thresholds, enabled=self.enabled)
        self.settings: Optional[Settings] = None
        self.gate: Optional[MeasurementGate] = None
        self.apply(settings)

    # ------------------------------------------------------------------------------ settings
    def check(self, settings: Settings) -> Settings:
        """The settings, or ConfigError when the goal they give is implausible with the current camera."""
        if self.camera is not None:
            if settings.config.image_bounds is not None:
                check_image_bounds(settings.config.image_bounds, self.camera.width, self.camera.height)
            problem = self.goals.resolve_new(self.settings, settings, self.camera)
            if problem:
                raise ConfigError(problem)
        return settings

    def apply(self, settings: Settings) -> None:
        """Valid settings take effect at the next tick; a new desired_* replaces a captured goal."""
        old, self.settings = self.settings, settings
        self.goals.desired_changed(old, settings)
        self.supervisor.thresholds = settings.thresholds
        if self.gate is None or self.gate.limits != settings.plausibility:
            self.gate = MeasurementGate(settings.plausibility)
        if self.robot is not None and self.joint_gate.limits != settings.joints:
            self.joint_gate = self._joint_gate(self.robot)
        if not self._can_build():
            return
        if self.controller is None or self.controller.config.method != settings.config.method or \
                (old is not None and old.fallback_to_ibvs != settings.fallback_to_ibvs):
            self._build_controller()
            return
        self.controller.update_config(settings.config)
        if self.fallback is not None:
            self.fallback.update_config(settings.config.replace(method='ibvs'))
        self._refresh_goal()

    def _can_build(self) -> bool:
        """The controller needs the camera, and in joint space the robot model."""
        return self.camera is not None and (self.space == 'camera' or self.robot is not None)

    def _build_controller(self) -> None:
        if not self._can_build():
            return
        config = self.settings.config
        self.controller = make_controller(config, self.camera, self.robot)
        self.fallback = (make_controller(config.replace(method='ibvs'), self.camera, self.robot)
                         if self.settings.fallback_to_ibvs and config.method != 'ibvs' else None)
        self.goal = None
        self._refresh_goal()

    def _refresh_goal(self) -> None:
        """The arbiter's goal, set on the controllers when it changed; an implausible one is not set (the
        supervisor reports fault with the reason)."""
        goal, self.goal_problem = self.goals.resolve(self.settings, self.camera)
        if goal is not None and not same_goal(goal, self.goal):
            self.goal = goal
            for controller in (self.controller, self.fallback):
                if controller is not None:
                    controller.set_goal(goal)
            self.gate.reset()

    # -------------------------------------------------------------------------------- events
    def set_camera(self, camera: PinholeCamera) -> str:
        """New intrinsics ('' when adopted: the controller is rebuilt for them), or why not: the image
        must contain the visibility bounds (3.22)."""
        bounds = self.settings.config.image_bounds
        try:
            if bounds is not None:
                check_image_bounds(bounds, camera.width, camera.height)
        except ConfigError as error:
            self.camera_problem = str(error)
            return self.camera_problem
        self.camera, self.camera_problem = camera, ''
        self._build_controller()
        return ''

    def set_robot(self, model: RobotModel, joint_names: Sequence[str] = ()) -> str:
        """Joint space: the arm's chain (the camera at hand_eye on its tip); '' when adopted, else why not.

        While enabled the model in use is kept: a different one stops the arm with fault (until the next
        disable, which adopts it if it passes the checks). It is adopted only when it names the joints of
        joint_states (`joint_names`, the last message's; () before one arrived) and allows no more speed
        than max_joint_speed (or, unset, than the first model)."""
        tool = model.with_tool(self.hand_eye if self.hand_eye is not None else np.eye(4))
        if self.robot is not None and _same_model(tool, self.robot):
            return ''
        problem = self._model_problem(tool, joint_names)
        if self.enabled and self.robot is not None:
            self.pending_model = None if problem else tool
            change, then = (problem, '') if problem else ('a different model', '; disable to adopt it')
            self.model_fault = (f'robot_description changed while enabled ({change}): the model the arm '
                                f'was enabled with stays in use{then}')
            return self.model_fault
        if problem:
            return problem
        self._adopt(tool)
        return ''

    def _model_problem(self, tool: RobotModel, joint_names: Sequence[str]) -> str:
        if joint_names and set(joint_names) != set(tool.joint_names):
            return (f'robot_description: joints {", ".join(tool.joint_names)} are not those of joint_states '
                    f'({", ".join(joint_names)})')
        bound = self.settings.joints.max_joint_speed or (() if self.robot is None else
                                                         tuple(self.robot.velocity))
        if bound and len(bound) != tool.n:
            return f'max_joint_speed: {len(bound)} speeds for the {tool.n} joints of robot_description'
        faster = [j for j in range(tool.n) if bound and tool.velocity[j] > bound[j]]
        if faster:
            j = faster[0]
            return (f'robot_description: joint {tool.joint_names[j]} allows {tool.velocity[j]:g} rad/s, more '
                    f'than max_joint_speed {bound[j]:g}')
        return ''

    def _adopt(self, tool: RobotModel) -> None:
        if self.robot is not None:
            self.model_note = f'robot model changed to {tool.name} ({tool.n} joints)'
        self.robot, self.pending_model, self.model_fault = tool, None, ''
        self.supervisor.command_size = tool.n
        self.joints = None
        self.joint_gate = self._joint_gate(tool)
        self._build_controller()

    def _joint_gate(self, tool: RobotModel) -> JointStateGate:
        return JointStateGate(tool.lower, tool.upper, tool.joint_names, self.settings.joints)

    def set_enabled(self, enabled: bool) -> None:
        """Enable (the controller starts afresh) or disable (clears a model fault, adopts a pending model)."""
        enabled = bool(enabled)
        if enabled and not self.enabled and self.controller is not None:
            self.controller.reset()
        if enabled:
            self.model_note = ''
        self.enabled = enabled
        if not enabled:
            self.model_fault = ''
            if self.pending_model is not None:
                self._adopt(self.pending_model)

    def capture_goal(self, now: float) -> Tuple[bool, str]:
        """(success, message): the newest usable measurement becomes the goal."""
        problem = 'no camera_info yet' if self.camera is None else \
            self.supervisor.data_problem(self._inputs(now))[1]
        if problem:
            return False, f'no goal captured: {problem}'
        m = self.measurement
        self.goals.capture(m.features_px, m.T_camera_target)
        self._refresh_goal()
        if self.goal_problem:
            problem, self.goals.captured = self.goal_problem, None
            self._refresh_goal()
            return False, f'no goal captured: {problem}'
        return True, f'goal captured from the image stamped {m.stamp:.3f}'

    def tracker_lost_at(self, stamp: float, reason: str) -> None:
        """The tracker lost the target in the image of this stamp."""
        self.tracker_lost = (stamp, reason)

    def reject(self, kind: str, reason: str) -> None:
        """An input the node could not even convert: a measurement or joint_states one stops the arm."""
        if kind in self.rejected:
            self.rejected[kind] = reason

    # -------------------------------------------------------------------------- measurements
    def features(self, stamp: float, points: np.ndarray, now: float) -> Tuple[bool, str]:
        """The features of one image; (a measurement was completed, why it was rejected or '')."""
        return self._pair('features', stamp, points, now)

    def pose(self, stamp: float, T_camera_target: np.ndarray, now: float) -> Tuple[bool, str]:
        """The target pose of one image; as `features`."""
        return self._pair('pose', stamp, T_camera_target, now)

    def _pair(self, kind: str, stamp: float, value, now: float) -> Tuple[bool, str]:
        self._pending[kind] = (stamp, value)
        features, pose = self._pending['features'], self._pending['pose']
        if features is None or pose is None or features[0] != pose[0] or self.camera is None:
            return False, ''
        self._pending = {'features': None, 'pose': None}
        return True, self.measure(stamp, features[1], pose[1], now)

    def measure(self, stamp: float, features_px: np.ndarray, T_camera_target: np.ndarray, now: float) -> str:
        """One image's features (undistorted px, target order) and target pose; '' when used, else why
        not (a rejected one stops the arm until a good one arrives)."""
        self._watch_clock(now)
        problem = self._before_jump(stamp) or self.gate.check(
            stamp, features_px, T_camera_target, self.target_points, self.camera,
            self.settings.feature_timeout)
        self.rejected['measurement'] = problem
        if not problem:
            self.measurement = Measurement(stamp, features_px, T_camera_target, now)
            self.clock_jump = ''
        return problem

    def features_fresh(self, now: float) -> bool:
        """The newest measurement is fresh at `now` (core.clock.age_problem: no older than feature_timeout,
        not stamped in the future)."""
        m = self.measurement
        return m is not None and not age_problem(now - m.stamp, self.settings.feature_timeout, 'features')

    def joint_positions(self, stamp: float, q: np.ndarray, now: float, publishers: int = 1,
                        sequence: Optional[int] = None) -> str:
        """Joint space: the arm's positions (model order); '' when used, else why not (stops the arm)."""
        self._watch_clock(now)
        if self.robot is None:
            return ''
        problem = self._before_jump(stamp) or self.joint_gate.check(
            stamp, q, self._commanded_speed(self.joint_gate.last_stamp), publishers, sequence)
        self.rejected['joint_states'] = problem
        if not problem:
            self.joints = (stamp, q)
        return problem

    def _commanded_speed(self, since: float) -> np.ndarray:
        """Largest |q̇| per joint of the commands acting since `since` (inf while disabled: another
        source may move the arm)."""
        if not self.enabled:
            return np.full(self.robot.n, np.inf)
        speed, horizon = np.zeros(self.robot.n), since - self.settings.max_latency_s - self.settings.dt
        for issued, qdot in reversed(self.commands):
            speed = np.maximum(speed, np.abs(qdot))
            if issued < horizon:
                break          # the command acting at the start of the window is the last one needed
        return speed

    def _joint_drift(self, now: float) -> Tuple[np.ndarray, np.ndarray]:
        """(low, high) per joint of the motion committed since the joint state in use was measured: each
        command sent since then for the time it acts until now, or zero instead (a watchdog or a stop)."""
        low, high = np.zeros(self.robot.n), np.zeros(self.robot.n)
        since, end = (now if self.joints is None else self.joints[0]), now
        for issued, qdot in reversed(self.commands):
            step = qdot * max(0.0, end - max(issued, since))
            low, high, end = low + np.minimum(step, 0.0), high + np.maximum(step, 0.0), issued
            if issued <= since:
                break
        return low, high

    def _previous_command(self, now: float) -> Optional[np.ndarray]:
        """The q̇ sent last, while the arm still holds it (a command older than two ticks has been
        replaced by zero, as command_watchdog's default timeout does); None: the arm is at rest."""
        if not self.commands or now - self.commands[-1][0] > 2.0 * self.settings.dt + 1e-9:
            return None
        return self.commands[-1][1]

    def _watch_clock(self, now: float) -> None:
        jump = self.clock.step(now, self.settings.feature_timeout + 2.0 * self.settings.dt)
        if jump:
            self.clock_jump = f'{jump}: waiting for data stamped after it'
            self.measurement = self.joints = self.tracker_lost = None
            self._pending = {'features': None, 'pose': None}
            self.gate.reset()
            if self.joint_gate is not None:
                self.joint_gate.reset()

    def _before_jump(self, stamp: float) -> str:
        if stamp <= self.clock.jump_time:
            return f'stamp {stamp:.3f} is not after the clock jump at {self.clock.jump_time:.3f}'
        return ''

    # ---------------------------------------------------------------------------------- tick
    def tick(self, now: float) -> Decision:
        """One control step: the supervisor's state, reason and command."""
        self._watch_clock(now)
        self.last.count += 1
        inputs = self._inputs(now)
        fallback = self._law(self.fallback, now) if self.fallback is not None else None
        previous = self.supervisor.state
        decision = self.supervisor.step(inputs, self._law(self.controller, now), fallback)
        self.changed = decision.state != previous
        stopped = decision.state != ServoState.SERVOING or decision.control_status != ControlStatus.OK
        if stopped and self.controller is not None:
            self.controller.record_stop()   # its latency prediction must know the arm got zero (or IBVS)
        if inputs.errors is not None:
            self.last.errors = inputs.errors
        if self.space == 'joint' and decision.command.publish and self.robot is not None:
            self.commands.append((now, np.asarray(decision.command.values, dtype=float)))
        return decision

    def _inputs(self, now: float) -> TickInputs:
        """What the supervisor needs of this tick."""
        m = self.measurement
        lost = ''
        if m is not None and self.tracker_lost is not None and self.tracker_lost[0] > m.stamp:
            lost = self.tracker_lost[1]
        errors = self._errors(m) if m is not None and self.goal is not None else None
        joint_age = None if self.joints is None else now - self.joints[0]
        return TickInputs(self.enabled, self.settings.feature_timeout, self._waiting(),
                          self.model_fault or self.goal_problem, None if m is None else now - m.stamp, lost,
                          '; '.join(reason for reason in self.rejected.values() if reason), errors, joint_age,
                          self.settings.joint_state_timeout, self.clock_jump)

    def _waiting(self) -> str:
        """Why servoing cannot start yet ('' when nothing is missing)."""
        if self.camera is None:
            return f'camera_info refused: {self.camera_problem}' if self.camera_problem else \
                'no camera_info yet'
        if self.space == 'joint' and self.robot is None:
            return 'no robot_description yet'
        if self.space == 'joint' and self.joints is None and not self.clock_jump:
            return 'no joint_states yet'
        if self.goal is None and not self.goal_problem:
            return 'no goal: set scenario or desired_pose, or call ~/capture_goal'
        return ''

    def _law(self, controller, now: float):
        """The supervisor's control law: the controller on the newest measurement, in the velocity box
        (camera space: in the tool frame with a hand-eye)."""
        def law():
            m = self.measurement
            drift = self._joint_drift(now) if self.space == 'joint' else None
            controller.set_latency(self._latency(m, now), drift)
            if self.space == 'joint':
                controller.set_previous_command(self._previous_command(now))
            depths = transform_points(m.T_camera_target, self.target_points)[:, 2]
            q = None if self.joints is None else self.joints[1]
            out = controller.compute(ServoMeasurement(m.features_px, depths,
                                                      invert_transform(m.T_camera_target), q))
            self.last.solve_time_us = out.solve_time_us
            self.last.achieved_rate = math.nan if out.achieved_rate is None else out.achieved_rate
            self.last.camera_twist = out.twist
            return out.status, out.reason, self._command(out)
        return law

    def _command(self, out) -> np.ndarray:
        """The command of a controller output, inside the limits: joint space q̇ in the joint speed box
        (removing the solver's tolerance), camera space the twist in the velocity box; with a hand-eye
        re-expressed in the tool frame and scaled uniformly back into the box (the lever arm adds ω x t
        to the linear part; the axis mask holds in the camera frame)."""
        if self.space == 'joint':
            return scale_into_box(out.joint_velocities, self.robot.velocity)
        config = self.settings.config
        twist = limit_twist(out.twist, *config.velocity_box())
        if self.hand_eye is None:
            return twist
        return limit_twist(twist_adjoint(self.hand_eye) @ twist, *config.velocity_box(masked=False))

    def _latency(self, m: Measurement, now: float) -> float:
        """How long after its image the next command starts to act: the measured age of the answered
        features (latency_compensation) plus uncertainty_latency_s, capped at max_latency_s."""
        s = self.settings
        age = now - m.stamp if s.latency_compensation else 0.0
        self.last.latency_s = min(s.max_latency_s, max(0.0, age) + s.command_latency_s)
        return self.last.latency_s

    def _errors(self, m: Measurement):
        """(max, rms feature error px, position error m, rotation error deg) against the goal."""
        distances = np.linalg.norm(m.features_px - self.goal.features_px, axis=1)
        position, rotation = pose_errors(invert_transform(m.T_camera_target), self.goal.camera_pose)
        return float(distances.max()), float(np.sqrt(np.mean(distances ** 2))), position, rotation

    # -------------------------------------------------------------------------------- report
    def level(self, decision: Decision) -> int:
        """OK, WARN or ERROR: fault is an error; lost, waiting while enabled and a changed robot model
        (until the next enable) are warnings."""
        if decision.state == ServoState.FAULT:
            return ERROR
        if decision.state == ServoState.LOST or (decision.state == ServoState.WAITING and self.enabled) \
                or self.model_note:
            return WARN
        return OK

    def status_values(self, decision: Decision) -> dict:
        """The key-values of the status report of this decision."""
        c, last = self.settings.config, self.last
        alpha = None if self.controller is None else self.controller.alpha
        values = {
            'reason': decision.reason, 'method': c.method, 'tick': last.count,
            'lambda': c.error_reduction_rate,
            'alpha': math.nan if alpha is None else float(alpha),
            'feature_error_max_px': last.errors[0], 'feature_error_rms_px': last.errors[1],
            'position_error_m': last.errors[2], 'rotation_error_deg': last.errors[3],
            'solve_time_us': last.solve_time_us, 'control_status': decision.control_status,
            'achieved_lambda': last.achieved_rate, 'latency_s': last.latency_s, 'space': self.space,
            'camera_twist': ' '.join(f'{v:.6g}' for v in last.camera_twist)}
        if self.model_note:
            values['robot_model'] = self.model_note
        return values


def _same_model(a: RobotModel, b: RobotModel) -> bool:
    return a.joints == b.joints and len(a.origins) == len(b.origins) and \
        all(np.array_equal(x, y) for x, y in zip(a.origins, b.origins))
