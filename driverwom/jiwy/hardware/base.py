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
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ...errors import DriverWomError, ExitCode


class HardwareError(DriverWomError):
    """The JIWY I/O failed (no answer, bad frame, device gone)."""

    exit_code = ExitCode.HARDWARE


class JiwyHardware(ABC):
    """Two joints, each a DC motor (duty cycle out) with an incremental encoder (angle in)."""

    name = "hardware"

    @abstractmethod
    def read(self) -> tuple[float, float]:
        """(pan, tilt) joint angles in radians."""

    @abstractmethod
    def write(self, pan_pwm: float, tilt_pwm: float) -> None:
        """Duty cycles in [-1, 1]."""

    def close(self) -> None:
        """Unpower both motors."""
        self.write(0.0, 0.0)

    def __enter__(self) -> JiwyHardware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
