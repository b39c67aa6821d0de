"""Time rules of every freshness test: an age is fresh only inside [-CLOCK_SKEW_S, timeout], and a clock
that runs backwards or jumps forward past a limit is a jump (`ClockWatch`).

A negative age means the data are stamped after "now": beyond the skew of two clocks of one machine,
that is a clock that jumped back (or a stamp from another clock), and such data are as unusable as old
ones.
"""
import math
from typing import Optional

#: Stamps up to this far ahead of the receiver's clock are accepted (same-machine clocks, /clock delivery).
CLOCK_SKEW_S = 0.05


def age_problem(age_s: float, timeout_s: float, what: str) -> str:
    """'' when `what` of this age is fresh, else why it is stale (old, or stamped in the future)."""
    if age_s < -CLOCK_SKEW_S:
        return f'{what} stamped {-age_s:.3f} s in the future (the clock jumped back?)'
    if not age_s <= timeout_s:
        return f'{what} {age_s:.3f} s old (timeout {timeout_s:g} s)'
    return ''


class ClockWatch:
    """Remembers the last time seen; `step(now)` tells a jump: backwards, or forward by more than limit_s."""

    def __init__(self):
        self.last: Optional[float] = None
        self.jump_time = -math.inf      # the time at which the last jump was seen

    def step(self, now: float, limit_s: float) -> str:
        """'' or a one-line description of the jump that ended at `now`."""
        last, self.last = self.last, now
        if last is None or 0.0 <= now - last <= limit_s:
            return ''
        self.jump_time = now
        direction = 'back' if now < last else 'forward'
        return f'the clock jumped {direction} by {abs(now - last):.3f} s (from {last:.3f} to {now:.3f})'
