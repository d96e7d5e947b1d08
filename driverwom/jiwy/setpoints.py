"""From a target position to smooth, legal pan/tilt setpoints.

Geometry: the camera sits at (x, y, height) looking along ``heading`` (degrees, counter-clockwise
from the +x axis of the site) when pan = 0; tilt = ``tilt_zero`` looks level, larger tilts look
up. So the pan angle to a target is its bearing minus the heading, and the tilt angle
``tilt_zero + atan2(dz, horizontal distance)``.

The pan range (300 degrees) does not cover the circle: a bearing has at most one (for ranges
over 360 degrees, several) legal joint angle, and a target in the dead zone behind the camera
parks the pan at the end stop it is already nearest to, rather than swinging the long way round
and back each time the target wobbles across the back. Each axis' setpoint then follows its
target with velocity and acceleration limits (braking curve v = sqrt(2*a*d)), so a jumping
target becomes a motion the motors can follow, and since the target is clamped inside the
end-stop margins, the braking curve also stops the setpoint before them.

When no fresh target has arrived for ``stale_after_s`` or the positioning daemon's liveliness
token is gone, the camera either holds (decelerates to a stop where it is) or returns home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..payloads import Position

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class MountPose:
    x: float  # metres, site coordinates
    y: float
    height: float
    heading: float  # radians, direction of pan = 0
    tilt_zero: float  # radians, joint angle that looks level


def aim(pose: MountPose, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(pan bearing relative to the heading in (-pi, pi], tilt joint angle, horizontal range)."""
    dx, dy = x - pose.x, y - pose.y
    horizontal = math.hypot(dx, dy)
    pan = math.remainder(math.atan2(dy, dx) - pose.heading, TWO_PI)
    tilt = pose.tilt_zero + math.atan2(z - pose.height, horizontal)
    return pan, tilt, horizontal


def legal_pan(bearing: float, current: float, lo: float, hi: float) -> float:
    """The joint angle within [lo, hi] that looks along ``bearing`` nearest to ``current``;
    in the dead zone, the limit nearest to ``current``."""
    best = None
    k = math.ceil((lo - bearing) / TWO_PI)
    angle = bearing + k * TWO_PI
    while angle <= hi:
        if best is None or abs(angle - current) < abs(best - current):
            best = angle
        angle += TWO_PI
    if best is not None:
        return best
    return lo if abs(current - lo) <= abs(current - hi) else hi


class AxisTrajectory:
    """Rate- and acceleration-limited follower of one axis' target, within [lo, hi].

    |velocity| <= vmax always; |acceleration| <= amax except on the final tick of an arrival,
    which may brake at up to 2*amax so the setpoint stops on the target, not past it.
    """

    __slots__ = ("acc", "amax", "hi", "lo", "pos", "vel", "vmax")

    def __init__(self, lo: float, hi: float, vmax: float, amax: float, pos: float = 0.0) -> None:
        self.lo, self.hi, self.vmax, self.amax = lo, hi, vmax, amax
        self.pos = min(max(pos, lo), hi)
        self.vel = self.acc = 0.0

    def stopping_point(self) -> float:
        """Where the setpoint comes to rest if it brakes as hard as allowed from now."""
        return self.pos + self.vel * abs(self.vel) / (2.0 * self.amax)

    def step(self, target: float, dt: float) -> None:
        lo, hi, amax = self.lo, self.hi, self.amax
        target = lo if target < lo else (hi if target > hi else target)
        error = target - self.pos
        distance = abs(error)
        # Fastest speed from which the setpoint can still stop at the target, in discrete steps.
        reach = math.sqrt(2.0 * amax * distance + (0.5 * amax * dt) ** 2) - 0.5 * amax * dt
        speed = min(self.vmax, reach, distance / dt)
        want = speed if error > 0.0 else -speed
        if distance <= abs(self.vel) * dt and abs(self.vel) <= 2.0 * amax * dt:
            # Arriving between two steps of the braking grid: stop on the target this tick
            # (braking at most 2*amax for one tick) instead of overshooting it.
            self.acc = -self.vel / dt
            self.pos, self.vel = target, 0.0
            return
        dv = want - self.vel
        max_dv = amax * dt
        if dv > max_dv:
            dv = max_dv
        elif dv < -max_dv:
            dv = -max_dv
        self.acc = dv / dt
        vel = self.vel + dv
        pos = self.pos + vel * dt
        if pos < lo or pos > hi:
            pos = lo if pos < lo else hi
            vel = 0.0
        self.pos, self.vel = pos, vel


TRACK, HOLD, HOME = "track", "hold", "home"


class SetpointGenerator:
    """Turns the latest target angles into per-tick pan/tilt setpoints (position, velocity,
    acceleration for the controllers' feed-forward).

    ``update(now, target, alive)`` takes the mailbox's ``(t_received, pan_bearing, tilt)`` tuple
    (or None before the first one) and whether the positioning daemon's token is present.
    """

    def __init__(
        self,
        pan: AxisTrajectory,
        tilt: AxisTrajectory,
        home: tuple[float, float],
        stale_after_s: float,
        on_stale: str = HOLD,
        dt: float = 0.001,
    ) -> None:
        if on_stale not in (HOLD, HOME):
            raise ValueError(f"on_stale must be {HOLD!r} or {HOME!r}, not {on_stale!r}")
        self.pan, self.tilt, self.dt = pan, tilt, dt
        self.home = home
        self.stale_after = stale_after_s
        self.on_stale = on_stale
        self.mode = HOLD
        self.pan_target = pan.pos
        self.tilt_target = tilt.pos

    def update(self, now: float, target: tuple[float, float, float] | None, alive: bool) -> None:
        if target is not None and alive and now - target[0] <= self.stale_after:
            self.mode = TRACK
            self.pan_target = legal_pan(target[1], self.pan.pos, self.pan.lo, self.pan.hi)
            self.tilt_target = target[2]
        elif self.mode == TRACK or (self.mode == HOLD and self.on_stale == HOME):
            self.mode = self.on_stale
            if self.mode == HOLD:
                self.pan_target = self.pan.stopping_point()
                self.tilt_target = self.tilt.stopping_point()
            else:
                self.pan_target, self.tilt_target = self.home
        self.pan.step(self.pan_target, self.dt)
        self.tilt.step(self.tilt_target, self.dt)


class TargetAimer:
    """Turns a decoded position message into the mailbox's ``(t_received, pan_bearing, tilt)``.

    Runs in the service thread, not in the loop. Positions without a fix are ignored
    (the target then goes stale); a target closer than ``min_range`` horizontally keeps the
    previous pan bearing, as the bearing of a point under the camera is noise.
    """

    def __init__(
        self, pose: MountPose, aim_height: float, use_target_z: bool, min_range: float
    ) -> None:
        self.pose, self.aim_height, self.use_target_z = pose, aim_height, use_target_z
        self.min_range = min_range
        self.last_pan = 0.0

    def __call__(self, message: Position, received: float) -> tuple[float, float, float] | None:
        x, y, z = message.x, message.y, message.z
        if not message.fix or x is None or y is None:
            return None
        if not self.use_target_z or z is None:
            z = self.aim_height
        pan, tilt, horizontal = aim(self.pose, x, y, z)
        if horizontal < self.min_range:
            pan = self.last_pan
        self.last_pan = pan
        return received, pan, tilt
