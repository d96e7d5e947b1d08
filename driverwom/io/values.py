"""The numbers of a recording, checked where they are read.

A recording is input like any other: ``inf`` or ``nan`` in a field, or a timestamp centuries
away, must stop at the reader as a ``RecordingError`` naming file and line, not crash the
replay's pacing, the screen's clock or the positioning engine later on. Each function takes
the field's text and raises ``ValueError`` with the problem in words.
"""

from __future__ import annotations

import math

from ..config import FREQ_RANGE_HZ

# Unix seconds: years 1653..2286, so time.localtime, ctime and the replay's sleeps all work.
TIMESTAMP_LIMIT_S = 1e10
# What a receiver can report, with room to spare; outside it the row is not a measurement.
RSSI_RANGE_DBM = (-200.0, 100.0)


def _finite(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} {text.strip()!r} is not a finite number")
    return value


def timestamp(text: str) -> float:
    value = _finite(text, "timestamp")
    if abs(value) > TIMESTAMP_LIMIT_S:
        raise ValueError(f"timestamp {text.strip()!r} is not Unix seconds (|t| > 1e10)")
    return value


def rssi(text: str) -> float:
    value = _finite(text, "RSSI")
    low, high = RSSI_RANGE_DBM
    if not low <= value <= high:
        raise ValueError(f"RSSI {text.strip()!r} is outside {low:g}..{high:g} dBm")
    return value


def freq_hz(text: str) -> int:
    """Channel centre in Hz; an empty field (the 2008 program's 'unknown') is 0. Only the
    upper bound of the config's range applies: a recording says what a radio reported."""
    if not text.strip():
        return 0
    value = _finite(text, "Freq")
    high = FREQ_RANGE_HZ[1]
    if not 0 <= value <= high:
        raise ValueError(f"Freq {text.strip()!r} is outside 0..{high:g} Hz")
    return round(value)
