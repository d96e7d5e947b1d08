"""What jiwyd needs from the JIWY's I/O: joint angles in, motor duty cycles out.

The report's Orocos build reached the PC-104 I/O card through the "abstract layer for device
interfaces" and gCSP through linkdrivers (sections 4.4-4.5): the controller never sees a
register. Here the same seam is ``JiwyHardware``. A real backend (anything-I/O card, EtherCAT,
a USB motor board) is one new module with one class implementing ``read``/``write``/``close``,
selected in the config as ``"backend": "mypackage.mymodule:MyJiwy"``.

Contract, per call from the 1 kHz loop:
- ``read()`` returns the (pan, tilt) joint angles in radians, zero at the home position,
  already converted from encoder counts (so quantisation shows up here). It must not block for
  more than a few tens of microseconds and raises ``HardwareError`` when the device does not
  answer; the loop then stops the motors and latches a fault.
- ``write(pan, tilt)`` sets the motor duty cycles in [-1, 1] (sign = direction, positive moves the
  joint angle up). The sanity layer has already limited them.
- ``close()`` leaves the motors unpowered; it must be safe to call twice.
- ``motor_bounds()`` says how far each motor could move its joint unseen (``MotorBounds``): the
  sanity layer's guarantee against a stuck encoder rests on it. The default describes the
  report's JIWY motors; a backend for other motors overrides it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from ...errors import DriverWomError, ExitCode


class HardwareError(DriverWomError):
    """The JIWY I/O failed (no answer, bad frame, device gone)."""

    exit_code = ExitCode.HARDWARE


@dataclass(frozen=True, slots=True)
class MotorBounds:
    """Worst-case motion of one joint for a given duty cycle: bounds, not estimates, because a
    stuck encoder leaves the sanity layer with nothing else to go by.

    Speed then obeys dv/dt <= accel_per_pwm * (duty - breakaway_pwm) - v / time_const_s while
    moving outwards (a DC motor behind an H-bridge, friction only ever helping), so the fastest
    the joint can turn is ``accel_per_pwm * time_const_s`` and an unpowered (shorted) motor
    coasts at most ``v * time_const_s`` further.
    """

    accel_per_pwm: float  # rad/s^2 at full duty from rest, at least what the motor gives
    time_const_s: float  # mechanical time constant with the motor shorted, at least the real one
    breakaway_pwm: float = 0.0  # duty that friction surely holds, at most the real one


class JiwyHardware(ABC):
    """Two joints, each a DC motor (duty cycle out) with an incremental encoder (angle in)."""

    name = "hardware"

    @abstractmethod
    def read(self) -> tuple[float, float]:
        """(pan, tilt) joint angles in radians."""

    @abstractmethod
    def write(self, pan_pwm: float, tilt_pwm: float) -> None:
        """Duty cycles in [-1, 1]."""

    def motor_bounds(self) -> tuple[MotorBounds, MotorBounds]:
        """(pan, tilt) motion bounds; these are the report's JIWY motors (the simulator's)."""
        from .sim import PAN, TILT, model_bounds

        return model_bounds(PAN), model_bounds(TILT)

    def close(self) -> None:
        """Unpower both motors."""
        self.write(0.0, 0.0)

    def __enter__(self) -> JiwyHardware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
