"""The servo supervisor: the state machine that decides, every tick, whether the arm may move.

MoveIt Servo's split is the model: the state machine and its rules live here, in the core (no ROS),
and the controller node only feeds it what it knows and publishes what it returns. One function,
`ServoSupervisor.step`, takes the inputs of a tick and returns the state, the reason and the command.

States and their command (the twist, or joint velocity, that the node publishes):
  disabled   not enabled: one zero command at the transition into it, then nothing (another command
             source may take over)
  waiting    enabled, but servoing cannot start yet (no camera_info, no goal, no features yet): zero
  fault      the goal is implausible, the robot model changed while enabled, or the control law
             failed (and no fallback answered): zero
  lost       the data stopped being usable (stale features or joint states, stamped in the future,
             the tracker lost the target, an input rejected as implausible, a clock jump): zero
  converged  every error within its threshold (leaving it needs RESUME_FACTOR times the feature
             threshold: no chattering at the goal): zero
  servoing   the control law's command
The rules are checked in that order: the first that applies wins.
"""
import enum
import math
from dataclasses import dataclass
from typing import Callable, Optional, Tuple

import numpy as np

from socovs_ros.core.clock import age_problem
from socovs_ros.core.servo import ControlStatus

#: Once converged, servoing resumes only when the feature error exceeds this many times the threshold.
RESUME_FACTOR = 2.0


class ServoState(enum.StrEnum):
    """The servo states; the value is the name the node reports."""

    DISABLED = 'disabled'
    WAITING = 'waiting'
    SERVOING = 'servoing'
    CONVERGED = 'converged'
    LOST = 'lost'
    FAULT = 'fault'


@dataclass(frozen=True)
class ConvergenceThresholds:
    """The goal is reached when every point is within feature_px of s*, the camera within position_m
    and rotation_deg of P*."""

    feature_px: float = 0.5
    position_m: float = 0.001
    rotation_deg: float = 0.1


@dataclass(frozen=True)
class TickInputs:
    """What the supervisor needs of one tick; every reason is '' when it does not apply.

    errors: (max feature error px, rms px, position error m, rotation error deg), None before a usable
    measurement. data_age_s: age of the newest usable measurement (None: none yet).
    """

    enabled: bool
    feature_timeout_s: float
    waiting: str = ''            # why servoing cannot start yet (no camera_info, no goal, no features)
    fault: str = ''              # why the loop cannot run: an implausible goal, a robot model changed
    data_age_s: Optional[float] = None
    tracker_lost: str = ''       # the tracker reported 'lost' for an image newer than the measurement
    rejected: str = ''           # the newest input was rejected by a plausibility gate
    errors: Optional[Tuple[float, float, float, float]] = None
    joint_age_s: Optional[float] = None        # joint space: age of the newest joint positions
    joint_timeout_s: float = math.inf
    clock_jump: str = ''         # the clock jumped; '' once data stamped after the jump arrived


@dataclass(frozen=True)
class Command:
    """A command to publish: `values` (zeros when stopping); `publish` False: publish nothing."""

    values: Optional[np.ndarray]

    @property
    def publish(self) -> bool:
        return self.values is not None


@dataclass(frozen=True)
class Decision:
    state: ServoState
    reason: str
    command: Command
    control_status: str = ''     # the control law's status of this tick ('' when it did not run)


#: The control law of one tick: () -> (status, reason, command values). Status OK means move.
ControlLaw = Callable[[], Tuple[str, str, np.ndarray]]


class ServoSupervisor:
    """Holds the previous state (for the transition rules) and applies `step` every tick."""

    def __init__(self, thresholds: ConvergenceThresholds, command_size: int = 6,
                 enabled: bool = False):
        self.thresholds = thresholds
        self.command_size = command_size
        self.state = ServoState.WAITING if enabled else ServoState.DISABLED

    def zero(self) -> Command:
        return Command(np.zeros(self.command_size))

    def step(self, inputs: TickInputs, control: ControlLaw,
             fallback: Optional[ControlLaw] = None) -> Decision:
        """The decision of one tick (the transition function); `control` runs only when servoing.

        `fallback` (IBVS in place of a failed SOCO or PBVS tick) answers when `control` fails; the
        decision then says so in its reason, with what the fallback does not enforce.
        """
        decision = self._decide(inputs, control, fallback)
        self.state = decision.state
        return decision

    def _decide(self, inputs: TickInputs, control: ControlLaw, fallback: Optional[ControlLaw]) -> Decision:
        problem = self._problem(inputs)
        if not inputs.enabled:
            command = self.zero() if self.state != ServoState.DISABLED else Command(None)
            return Decision(ServoState.DISABLED, problem[1], command)
        if problem[0] is not None:
            return Decision(problem[0], problem[1], self.zero())
        if self._converged(inputs.errors):
            return Decision(ServoState.CONVERGED, '', self.zero())
        status, reason, values = _answer(control)
        if status == ControlStatus.OK:  # the reason may note a reduced rate (the fastest feasible decrease)
            return Decision(ServoState.SERVOING, reason, Command(values), status)
        if fallback is not None:
            fallback_status, fallback_reason, fallback_values = _answer(fallback)
            if fallback_status == ControlStatus.OK:
                return Decision(ServoState.SERVOING,
                                f'fallback to ibvs after {status}: {reason} (the IBVS law does not enforce '
                                'the visibility (3.22) and velocity (3.23) constraints of SOCO; the '
                                'velocity limits are applied to its command)',
                                Command(fallback_values), status)
            reason = f'{reason}; the ibvs fallback failed too ({fallback_status}: {fallback_reason})'
        return Decision(ServoState.FAULT, f'{status}: {reason}', self.zero(), status)

    def _problem(self, inputs: TickInputs):
        """(state, reason) of the first rule that stops the arm, or (None, '')."""
        if inputs.fault:
            return ServoState.FAULT, inputs.fault
        if inputs.waiting:
            return ServoState.WAITING, inputs.waiting
        state, reason = self.data_problem(inputs)
        if state is None and inputs.errors is None:
            return ServoState.WAITING, 'no errors against the goal yet'
        return state, reason

    @staticmethod
    def data_problem(inputs: TickInputs):
        """(state, reason) when the measurement cannot be used (none, stale, lost, rejected); (None, '')."""
        if inputs.clock_jump:
            return ServoState.LOST, inputs.clock_jump
        if inputs.rejected:
            return ServoState.LOST, f'rejected: {inputs.rejected}'
        if inputs.data_age_s is None:
            return ServoState.WAITING, 'no features yet'
        stale = age_problem(inputs.data_age_s, inputs.feature_timeout_s, 'newest features are')
        if stale:
            return ServoState.LOST, stale.replace('timeout', 'feature_timeout')
        if inputs.tracker_lost:
            return ServoState.LOST, f'tracker: {inputs.tracker_lost}'
        if inputs.joint_age_s is not None:
            stale = age_problem(inputs.joint_age_s, inputs.joint_timeout_s, 'newest joint_states are')
            if stale:
                return ServoState.LOST, stale.replace('timeout', 'joint_state_timeout')
        return None, ''

    def _converged(self, errors) -> bool:
        t = self.thresholds
        feature_limit = t.feature_px * (RESUME_FACTOR if self.state == ServoState.CONVERGED else 1.0)
        return errors[0] <= feature_limit and errors[2] <= t.position_m and errors[3] <= t.rotation_deg


def _answer(law: ControlLaw):
    """The law's (status, reason, command); an exception is a 'solver_failed' answer (the arm stops, the
    loop goes on), never raised."""
    try:
        return law()
    except Exception as exc:  # a control loop must get an answer
        return ControlStatus.SOLVER_FAILED, f'internal error: {type(exc).__name__}: {exc}', None
