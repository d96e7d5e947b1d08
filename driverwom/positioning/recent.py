"""Each AP's latest reading, held for a bounded age, so positions come from partial scans.

A real radio sweeps its channels one after the other and the scanner writes a row every
period, so a row holds only the APs whose channel was visited since the previous one: with
the APs on three channels no row need hold three of them (``docs/kernel.md``). Every
trilateration method needs three ranges at one instant. The memory supplies the missing ones
from each AP's latest reading while it is younger than ``max_age_s``, with its age (the
radio's own age of the reading plus the time since the scan that carried it), and
``inflate_sigma`` widens a range by how far the receiver may have moved since, so an old
reading weighs less than a fresh one.

A row that holds enough APs to position alone (``min_aps``) is left as it is: its readings say
where the receiver is now, and padding it with older ones only adds bias (on the walks of the
shared datasets, full scans at 4 Hz, padding made the closed-form methods and their Kalman
filters worse, and gained nothing elsewhere).

The RSSI-fed filters do not use it: they fold each partial scan into their posterior
themselves, and a remembered reading fed to them again would count twice.

``RecentReadings`` is the daemon's form (one scan at a time), ``remember`` the same rule over a
whole recording at once for ``evaluate``; they give the same arrays (tested).
"""

from __future__ import annotations

import numpy as np

# The oldest reading a row keeps: a three-channel sweep revisits each channel once per cycle and
# rows leave every 0.1 s, so a reading is at most one cycle plus one period old when the next
# visit brings a new one; twice the cycle plus a period survives one visit in which the AP's
# beacon was missed. Longer would keep readings from where the receiver no longer is.
MAX_AGE_S = 0.6
# How fast the receiver may move: a brisk walk, the upper bound of the simulated walks and of
# an indoor robot among people. The distance to an AP may have changed by up to this times the
# reading's age.
SPEED_MS = 1.5
# The fewest APs a 2-D fix needs: a row with fewer is completed from the memory.
MIN_APS = 3


def clean_ages(age: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """The radio's ages in seconds, shaped like the RSSI; an age a radio cannot state (None,
    NaN, negative, infinite) counts as new: the radio delivered the reading with this scan."""
    if age is None:
        return np.zeros(shape)
    a = np.broadcast_to(np.asarray(age, dtype=float), shape)
    return np.where(np.isfinite(a) & (a > 0), a, 0.0)


def inflate_sigma(sigma_m: np.ndarray, age_s: np.ndarray, speed_ms: float = SPEED_MS) -> np.ndarray:
    """Range sigmas widened by the distance the receiver may have covered since each reading
    (``speed_ms * age``), added in quadrature to the shadowing's spread."""
    return np.hypot(sigma_m, speed_ms * np.nan_to_num(age_s))


def _check(max_age_s: float) -> float:
    if not max_age_s >= 0:
        raise ValueError(f"max_age_s must be >= 0, got {max_age_s}")
    return float(max_age_s)


class RecentReadings:
    """The latest reading of each of ``n`` APs (config column order), completing rows with
    fewer than ``min_aps`` readings. ``max_age_s`` = 0 turns the memory off: every row then
    holds its own scan's readings only, as before. A scan
    stamped earlier than the previous one (the clock was stepped back) forgets everything:
    the stored ages would be meaningless."""

    def __init__(self, n: int, max_age_s: float = MAX_AGE_S, min_aps: int = MIN_APS) -> None:
        self.max_age_s = _check(max_age_s)
        self.min_aps = min_aps
        self._rssi = np.full(n, np.nan)
        self._freq = np.full(n, np.nan)
        self._seen = np.full(n, np.nan)  # when each stored reading was observed (scan clock)
        self._last_t = -np.inf

    def update(
        self, t: float, rssi: np.ndarray, freq: np.ndarray, age: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One scan at ``t``: its RSSI (n,) (NaN = not heard), frequencies (n,) and the radio's
        ages (n,) -> RSSI, frequencies and ages (n,) of the readings to position from (NaN
        where there is none young enough; the frequency is the scan's there)."""
        rssi = np.asarray(rssi, dtype=float)
        freq = np.asarray(freq, dtype=float)
        a = clean_ages(age, rssi.shape)
        if t < self._last_t:
            self._seen[:] = np.nan
        self._last_t = t
        heard = np.isfinite(rssi)
        self._rssi[heard], self._freq[heard] = rssi[heard], freq[heard]
        self._seen[heard] = t - a[heard]
        carried_age = t - self._seen
        with np.errstate(invalid="ignore"):
            keep = carried_age <= self.max_age_s if self.max_age_s > 0 else np.zeros_like(heard)
        self._seen[~(keep | heard)] = np.nan  # stale: dropped for good
        carried = keep & ~heard & (np.count_nonzero(heard) < self.min_aps)
        return (
            np.where(heard, rssi, np.where(carried, self._rssi, np.nan)),
            np.where(carried, self._freq, freq),
            np.where(heard, a, np.where(carried, carried_age, np.nan)),
        )


def remember(
    times: np.ndarray,
    rssi: np.ndarray,
    freq: np.ndarray,
    age: np.ndarray | None = None,
    max_age_s: float = MAX_AGE_S,
    min_aps: int = MIN_APS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``RecentReadings`` run over a whole recording: ``times`` (m,), ``rssi``/``freq``/``age``
    (m, n) -> the RSSI, frequencies and ages (m, n) each row positions from."""
    times = np.asarray(times, dtype=float)
    rssi = np.asarray(rssi, dtype=float)
    freq = np.asarray(freq, dtype=float)
    max_age_s = _check(max_age_s)
    m, n = rssi.shape
    a = clean_ages(age, rssi.shape)
    heard = np.isfinite(rssi)
    if m == 0 or max_age_s == 0:
        return np.where(heard, rssi, np.nan), freq.copy(), np.where(heard, a, np.nan)
    rows = np.arange(m)[:, None]
    last = np.maximum.accumulate(np.where(heard, rows, -1), axis=0)  # latest row heard in
    src = np.maximum(last, 0)
    cols = np.arange(n)[None, :]
    segment = np.concatenate([[0], np.cumsum(np.diff(times) < 0)])  # clock stepped back
    carried_age = times[:, None] - (times[src] - a[src, cols])
    short = np.count_nonzero(heard, axis=1) < min_aps
    carried = (
        ~heard
        & short[:, None]
        & (last >= 0)
        & (segment[src] == segment[:, None])
        & (carried_age <= max_age_s)
    )
    return (
        np.where(heard, rssi, np.where(carried, rssi[src, cols], np.nan)),
        np.where(carried, freq[src, cols], freq),
        np.where(heard, a, np.where(carried, carried_age, np.nan)),
    )
