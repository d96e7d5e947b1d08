"""Single-slot, last-value-wins hand-off between threads without a lock.

The report's JIWY controller reads its setpoints through Orocos' lock-free ports so that the
hard real-time task never waits for the soft real-time one (section 4.6). The Python equivalent:
the writer builds a new immutable tuple and rebinds one attribute; the reader loads that
attribute once. Rebinding a reference is a single store (atomic under the GIL, and a per-object
atomic store on free-threaded builds), so the reader sees either the old or the new tuple, never
a mix, and neither side ever blocks. Older values are simply overwritten: a controller wants the
latest setpoint, not a queue of stale ones.
"""

from __future__ import annotations

import itertools
from typing import Generic, TypeVar

T = TypeVar("T")


class Mailbox(Generic[T]):
    """Holds ``(seq, value)``; ``seq`` counts puts so a reader can tell a new value from an old one.

    ``value`` must be immutable (a tuple of floats, typically): the mailbox hands out the very
    object it was given. With one writer (each of jiwyd's mailboxes has one) ``seq`` only grows;
    concurrent writers still never tear a value, but the last store wins, whatever its number.
    """

    __slots__ = ("_counter", "_slot")

    def __init__(self, initial: T) -> None:
        # itertools.count.__next__ is one C call, so concurrent writers still get unique numbers.
        self._counter = itertools.count(1)
        self._slot: tuple[int, T] = (0, initial)

    def put(self, value: T) -> None:
        self._slot = (next(self._counter), value)

    def get(self) -> tuple[int, T]:
        return self._slot
