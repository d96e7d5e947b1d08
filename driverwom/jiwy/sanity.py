"""The safety layer between the controllers and the motors (the report's SanityCheck process).

Whatever the controllers ask for, per axis and per tick:
- the duty cycle is limited to +-pwm_max (NaN counts as a fault);
- no drive outwards once the joint is inside the guard band next to a mechanical end stop, and
  full braking when the joint could not stop before the guard band at the braking deceleration
  it is sure to have;
- no drive in the direction of motion above the velocity limit (the shorted motor brakes);
- encoder watchdog: driving hard (|duty| >= fault_pwm) for fault_time_s without the encoder moving
  fault_min_move means a stuck encoder, a broken wire or a blocked joint: both motors stop and the
  fault stays latched until restart (an incremental encoder that lost counts needs re-homing).

A read failure is latched here too, by the cycle, so every path to "motors off" goes through one
place that the status reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Below this speed (rad/s) the joint is not driven towards a near end stop but not braked either:
# encoder quantisation alone makes the estimate flicker by ~0.15 rad/s.
BRAKE_MIN_SPEED = 0.5

FAULT_ENCODER_PAN = 1
FAULT_ENCODER_TILT = 2
FAULT_READ = 4
FAULT_WRITE = 8
FAULT_NAN = 16
FAULT_NAMES = {
    FAULT_ENCODER_PAN: "pan encoder: driving without movement",
    FAULT_ENCODER_TILT: "tilt encoder: driving without movement",
    FAULT_READ: "hardware read failed",
    FAULT_WRITE: "hardware write failed",
    FAULT_NAN: "controller produced NaN",
}


def fault_names(faults: int) -> list[str]:
    return [text for bit, text in FAULT_NAMES.items() if faults & bit]


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """What the sanity layer knows of one joint, in radians and seconds."""

    stop_lo: float  # mechanical end stops
    stop_hi: float
    guard: float  # keep-out band inside each end stop
    pwm_max: float
    velocity_limit: float  # rad/s
    brake_acc: float  # deceleration full reverse drive is sure to give, rad/s^2


@dataclass(frozen=True, slots=True)
class FaultWatch:
    fault_pwm: float = 0.25
    fault_time_s: float = 0.2
    fault_min_move: float = math.radians(0.05)


class _AxisGuard:
    """Velocity estimate and encoder watchdog of one axis (plain floats, no allocation)."""

    __slots__ = (
        "alpha",
        "anchor",
        "applied",
        "driven_s",
        "fault_bit",
        "hi_guard",
        "last",
        "lim",
        "lo_guard",
        "velocity",
    )

    def __init__(self, lim: AxisLimits, fault_bit: int, dt: float, velocity_filter_s: float):
        self.lim = lim
        self.fault_bit = fault_bit
        self.lo_guard = lim.stop_lo + lim.guard
        self.hi_guard = lim.stop_hi - lim.guard
        self.alpha = dt / (velocity_filter_s + dt)
        self.reset(0.0)

    def reset(self, position: float) -> None:
        self.last = self.anchor = position
        self.velocity = self.applied = self.driven_s = 0.0


class Sanity:
    """Limits both axes' duty cycles each tick and latches faults (bit mask ``faults``)."""

    def __init__(
        self,
        pan: AxisLimits,
        tilt: AxisLimits,
        watch: FaultWatch | None = None,
        dt: float = 0.001,
        velocity_filter_s: float = 0.004,
    ) -> None:
        self.dt = dt
        self.watch = watch or FaultWatch()
        self.pan = _AxisGuard(pan, FAULT_ENCODER_PAN, dt, velocity_filter_s)
        self.tilt = _AxisGuard(tilt, FAULT_ENCODER_TILT, dt, velocity_filter_s)
        self.faults = 0
        self.interventions = 0  # ticks where a limit changed a controller's output

    def reset(self, pan: float, tilt: float) -> None:
        self.pan.reset(pan)
        self.tilt.reset(tilt)

    def latch(self, fault: int) -> None:
        self.faults |= fault

    def limit(self, pan_pos: float, tilt_pos: float, pan_u: float, tilt_u: float):
        """Duty cycles safe to write now, given this tick's measured angles."""
        pan_u = self._axis(self.pan, pan_pos, pan_u)
        tilt_u = self._axis(self.tilt, tilt_pos, tilt_u)
        if self.faults:
            pan_u = tilt_u = 0.0
        self.pan.applied, self.tilt.applied = pan_u, tilt_u
        return pan_u, tilt_u

    def _axis(self, g: _AxisGuard, pos: float, u: float) -> float:
        lim, watch = g.lim, self.watch
        v = g.velocity = g.velocity + g.alpha * ((pos - g.last) / self.dt - g.velocity)
        g.last = pos
        # Encoder watchdog on the duty cycle applied during the tick that just ended.
        if abs(pos - g.anchor) >= watch.fault_min_move:
            g.anchor, g.driven_s = pos, 0.0
        elif abs(g.applied) >= watch.fault_pwm:
            g.driven_s += self.dt
            if g.driven_s >= watch.fault_time_s:
                self.faults |= g.fault_bit
        else:
            g.driven_s = 0.0
        if u != u:  # NaN
            self.faults |= FAULT_NAN
            return 0.0
        wanted = u
        if u > lim.pwm_max:
            u = lim.pwm_max
        elif u < -lim.pwm_max:
            u = -lim.pwm_max
        stop_at = pos + v * abs(v) / (2.0 * lim.brake_acc)
        if abs(v) > BRAKE_MIN_SPEED and (stop_at > g.hi_guard if v > 0.0 else stop_at < g.lo_guard):
            u = -lim.pwm_max if v > 0.0 else lim.pwm_max  # brake now or hit the stop
        else:
            outwards = (pos >= g.hi_guard and u > 0.0) or (pos <= g.lo_guard and u < 0.0)
            too_fast = abs(v) > lim.velocity_limit and (u > 0.0) == (v > 0.0)
            if outwards or too_fast:
                u = 0.0
        if u != wanted:
            self.interventions += 1
        return u
