"""The executed motion of a velocity-commanded joint drive: a first-order velocity loop with saturation.

Each joint's executed velocity v follows the held command u as

    dv/dt = clip((u - v)/τ, -a_max, a_max)                                              (D.1)

(τ = time_constant_s of the velocity loop, a_max the drive's acceleration saturation). τ = 0 and
a_max = inf is the ideal drive (v = u at once, today's simulator and mock); τ = 0 with a finite a_max
ramps v at a_max until it reaches u. `drive_step` integrates (D.1) in closed form over a time with u
constant: first the saturated ramp while |u - v| > a_max τ, then the exponential v = u - (u - v₁)e^{-t/τ},
whose acceleration (u - v)/τ stays within a_max. The simulator (core.simulator) and mock_camera_robot
both execute commands with it.
"""
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np

#: rad/s (m/s): a velocity loop this close to its command holds it exactly (the exponential's tail would
#: otherwise creep forever: an arm commanded zero comes to rest, as a real drive does, within
#: τ ln(v / SETTLED) of the zero: 0.7 s from 1 rad/s at τ = 50 ms)
SETTLED = 1e-6


@dataclass(frozen=True)
class Drive:
    """The drives of an arm: velocity-loop time constant (s) and acceleration saturation per joint."""

    time_constant_s: float = 0.0
    acceleration: Tuple[float, ...] = ()     # a_max per joint; () or inf: no saturation

    @property
    def ideal(self) -> bool:
        """The command is executed at once (no lag, no saturation)."""
        return self.time_constant_s <= 0.0 and not any(math.isfinite(a) for a in self.acceleration)

    def lag(self, dt: float) -> float:
        """δ (s): how much further than its commands the drive travels, per unit of its velocity, once
        they stop (τ, plus Δt/2 when it saturates: braking commands step down by a_max Δt each tick of Δt
        and the saturated drive ramps down at a_max, half a tick behind; see core.controllers)."""
        saturates = any(math.isfinite(a) for a in self.acceleration)
        return self.time_constant_s + (0.5 * dt if saturates else 0.0)

    def displacements(self, v, u, times) -> np.ndarray:
        """(N, n): ∫₀ᵗ v dt of every joint at each of the N times under the held command u, from v (the
        closed form of drive_step, for many times at once: the saturated ramp, then the exponential)."""
        v, u = np.asarray(v, dtype=float), np.asarray(u, dtype=float)
        t = np.asarray(times, dtype=float)[:, None]
        tau = self.time_constant_s
        a = np.asarray(self.acceleration or (math.inf,) * len(u), dtype=float)
        error = u - v
        with np.errstate(invalid='ignore'):
            ramp = np.where(np.isfinite(a) & (np.abs(error) > a * tau), (np.abs(error) - a * tau) / a, 0.0)
        slope = np.where(ramp > 0.0, np.copysign(np.where(np.isfinite(a), a, 0.0), error), 0.0)
        r = np.minimum(t, ramp)
        moved = v * r + 0.5 * slope * r * r
        h = t - r
        rest = u - (v + slope * ramp)              # the error left for the exponential
        if tau <= 0.0:
            return moved + u * h
        return moved + u * h + rest * tau * np.expm1(-h / tau)

    def step(self, v: Sequence[float], u: Sequence[float], h: float) -> Tuple[list, list]:
        """(executed velocity after h s, displacement over them) per joint under the held command u."""
        limits = self.acceleration or (math.inf,) * len(u)
        moved = [drive_step(vi, ui, h, self.time_constant_s, ai) for vi, ui, ai in zip(v, u, limits)]
        return [m[0] for m in moved], [m[1] for m in moved]


def drive_step(v: float, u: float, h: float, tau: float, a_max: float) -> Tuple[float, float]:
    """(v(h), ∫₀ʰ v dt) of (D.1) for one joint from v(0) = v under the constant command u (closed form)."""
    error, travelled = u - v, 0.0
    if math.isfinite(a_max) and abs(error) > a_max * tau:       # saturated: v ramps at a_max
        ramp = min(h, (abs(error) - a_max * tau) / a_max)
        slope = math.copysign(a_max, error)
        travelled = v * ramp + 0.5 * slope * ramp * ramp
        v, h = v + slope * ramp, h - ramp
        error = u - v
    if h <= 0.0:
        return v, travelled
    if tau <= 0.0:
        return u, travelled + u * h
    decay = math.exp(-h / tau)
    v_end = u if abs(error * decay) < SETTLED else u - error * decay
    return v_end, travelled + u * h - error * tau * -math.expm1(-h / tau)
