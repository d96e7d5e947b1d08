"""Simulated time: run the real cycle at exactly 1 kHz against the simulated plant, as fast as
the CPU allows, so tests check control behaviour without depending on the machine's timing."""

from __future__ import annotations

from collections.abc import Callable

from .cycle import JiwyCycle


class SimClock:
    """A clock that only moves when told to; pass it to the hardware and the mailbox writers."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def run_ticks(
    cycle: JiwyCycle,
    clock: SimClock,
    seconds: float,
    dt: float = 0.001,
    each: Callable[[float], object] | None = None,
) -> None:
    """Advance ``clock`` by ``dt`` and tick, ``seconds/dt`` times; ``each(t)`` runs before
    every tick (to inject targets or faults at given times)."""
    for _ in range(round(seconds / dt)):
        clock.t += dt
        if each is not None:
            each(clock.t)
        cycle.tick(clock.t)
