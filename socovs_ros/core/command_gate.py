"""The command watchdog's rule (issue #20): forward a velocity command to the arm, or zero it.

A command (joint velocities in the model's order, or a camera twist [vx, vy, vz, wx, wy, wz]) is
forwarded when it is fresh, finite, of the expected size and within the per-joint (per-axis) speed
limits, and the controller's heartbeat (its ~/status) is fresh; anything else gets an exactly zero
command. Between commands, `idle` says whether the arm must be sent zeros: no command forwarded within
command_timeout, or no heartbeat within heartbeat_timeout. An age is fresh when it lies in
[0, timeout]: a negative age (a clock that ran backwards, a stamp from the future) is stale as well.
Times are seconds of one clock (the watchdog's); `stamp` of a stamped command is of the sender's.
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

#: Relative slack of the speed check: the controller scales its command into the box in floating point.
SPEED_TOLERANCE = 1e-9


@dataclass(frozen=True)
class GateLimits:
    """What a forwarded command must satisfy: |value_i| <= speed[i] (len(speed) values), and the ages."""

    speed: Tuple[float, ...]
    command_timeout: float
    heartbeat_timeout: float

    @property
    def size(self) -> int:
        return len(self.speed)


def age_problem(what: str, age: float, timeout: float) -> str:
    """'' when 0 <= age <= timeout, else why `what` is stale (one line)."""
    if math.isnan(age) or age > timeout:
        return f'{what} {age:.3f} s old (limit {timeout:.3f} s)'
    if age < 0.0:
        return f'{what} {-age:.3f} s in the future (a clock jumped back)'
    return ''


def command_problem(values: Sequence[float], limits: GateLimits) -> str:
    """'' for a command of limits.size finite values within the speed limits, else why not (one line)."""
    if len(values) != limits.size:
        return f'command has {len(values)} values, expected {limits.size}'
    for i, (value, speed) in enumerate(zip(values, limits.speed)):
        if not math.isfinite(value):
            return f'command value {i} is {value}'
        if abs(value) > speed * (1.0 + SPEED_TOLERANCE):
            return f'command value {i} is {value:.6g}, beyond its speed limit {speed:.6g}'
    return ''


class CommandGate:
    """The watchdog's state: when the last command was forwarded and the last heartbeat arrived."""

    def __init__(self, limits: GateLimits):
        self.limits = limits
        self.last_forwarded = -math.inf
        self.last_heartbeat = -math.inf

    def heartbeat(self, now: float) -> None:
        self.last_heartbeat = now

    def check(self, values: Sequence[float], now: float, stamp: Optional[float] = None,
              stamp_now: Optional[float] = None) -> str:
        """'' to forward the command that arrived at `now` (and it counts as forwarded), else why it is
        zeroed. A stamped command (a TwistStamped) is also fresh only while `stamp_now - stamp` (the
        sender's clock) lies in [0, command_timeout]."""
        problem = self._heartbeat_problem(now) or command_problem(values, self.limits)
        if not problem and stamp is not None:
            problem = age_problem('command stamp', stamp_now - stamp, self.limits.command_timeout)
        if not problem:
            self.last_forwarded = now
        return problem

    def idle(self, now: float) -> str:
        """'' while the last forwarded command is fresh and the heartbeat too, else why the arm must get
        a zero now."""
        if self.last_forwarded == -math.inf:
            return 'no command yet'
        return self._heartbeat_problem(now) or \
            age_problem('last command', now - self.last_forwarded, self.limits.command_timeout)

    def _heartbeat_problem(self, now: float) -> str:
        if self.last_heartbeat == -math.inf:
            return 'no controller heartbeat yet'
        return age_problem('controller heartbeat', now - self.last_heartbeat, self.limits.heartbeat_timeout)
