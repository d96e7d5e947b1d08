"""The random part of the radio world: shadowing, fading, quantisation, sensitivity, dropouts.

Shadowing follows Gudmundson's model: an AR(1) process per AP whose correlation between two
scans is exp(-moved/decorr_m - elapsed/decorr_s), so a walking receiver sees slow swells over a
few metres and a standing one a slow drift (people and doors change the room over minutes).
Fast fading is drawn fresh per scan (Rician, strong direct ray when no wall is in the way), then
the card's view is applied: integer dBm, nothing below its sensitivity, and beacons missed now
and then, more often when the signal is weak.

Each random ingredient has its own generator, so the numbers do not depend on how a recording is
cut into blocks: 1 000 scans at once equal ten blocks of 100 (tested).
"""

from __future__ import annotations

import math

import numpy as np

from .environment import RadioEnvironment

# A step that decorrelates by more than e^-10 is a full restart; capping the decay per step keeps
# the blockwise recursion below within float range (e^(10*64) < 1e308).
_MAX_DECAY_PER_STEP = 10.0
_CHUNK = 64


def ar1_filter(rho: np.ndarray, innovations: np.ndarray, state: np.ndarray) -> np.ndarray:
    """s_k = rho_k * s_(k-1) + innovations_k for every column, from s_(-1) = ``state``.

    Vectorised over time in chunks: s_k = P_k * (s_(-1) + sum_(j<=k) innovations_j / P_j) with
    P_k the running product of rho, which stays representable for ``_CHUNK`` steps because each
    rho is at least e^-10 (see ``_MAX_DECAY_PER_STEP``).
    """
    rho = np.maximum(rho, math.exp(-_MAX_DECAY_PER_STEP))
    out = np.empty_like(innovations)
    for start in range(0, len(rho), _CHUNK):
        stop = start + _CHUNK
        product = np.exp(np.cumsum(np.log(rho[start:stop])))[:, None]
        out[start:stop] = product * (state + np.cumsum(innovations[start:stop] / product, axis=0))
        state = out[min(stop, len(rho)) - 1]
    return out


def rician_gain_db(k_linear: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Power gain in dB of a Rician channel with mean power 1, from two normals per draw.

    ``k_linear`` is the ratio of direct to scattered power; 0 gives Rayleigh fading.
    """
    direct = np.sqrt(k_linear / (k_linear + 1))
    scatter = np.sqrt(1 / (2 * (k_linear + 1)))
    real = direct + scatter * normals[..., 0]
    imag = scatter * normals[..., 1]
    return 10 * np.log10(real * real + imag * imag + 1e-12)


class Channel:
    """Turns mean powers into what a WLAN card reports, remembering the shadowing between calls."""

    def __init__(self, env: RadioEnvironment, seed_sequence: np.random.SeedSequence) -> None:
        self.env = env
        self.params = env.params
        shadow, fading, dropout = (np.random.default_rng(s) for s in seed_sequence.spawn(3))
        self._shadow_rng, self._fading_rng, self._dropout_rng = shadow, fading, dropout
        self._state: np.ndarray | None = None  # unit-variance shadowing, one per AP
        self._last: tuple[float, np.ndarray] | None = None  # time and position of the last scan

    def shadowing_db(self, t: np.ndarray, rx: np.ndarray) -> np.ndarray:
        """Correlated log-normal shadowing (n, m) along the receiver's path."""
        m = len(self.env.macs)
        if self._state is None or self._last is None:
            self._state = self._shadow_rng.standard_normal(m)
            self._last = (float(t[0]), rx[0])
        last_t, last_rx = self._last
        moved = np.linalg.norm(np.diff(rx, axis=0, prepend=last_rx[None, :]), axis=1)
        elapsed = np.diff(t, prepend=last_t)
        p = self.params
        rho = np.exp(-moved / p.shadow_decorr_m - np.abs(elapsed) / p.shadow_decorr_s)
        rho = np.maximum(rho, math.exp(-_MAX_DECAY_PER_STEP))
        scale = np.sqrt(1 - rho * rho)[:, None]
        unit = ar1_filter(rho, scale * self._shadow_rng.standard_normal((len(t), m)), self._state)
        self._state = unit[-1]
        self._last = (float(t[-1]), rx[-1])
        return unit * self.env.sigma

    def fading_db(self, los: np.ndarray) -> np.ndarray:
        p = self.params
        k_db = np.where(los, p.rician_k_los_db, p.rician_k_nlos_db)
        normals = self._fading_rng.standard_normal((*los.shape, 2))
        return rician_gain_db(10 ** (k_db / 10), normals)

    def missed(self, rssi: np.ndarray) -> np.ndarray:
        """Which readings the card does not report: below sensitivity, or the beacon was missed."""
        p = self.params
        span = max(p.weak_start_dbm - p.rx_sensitivity_dbm, 1e-9)
        weakness = np.clip((p.weak_start_dbm - rssi) / span, 0.0, 1.0)
        miss_probability = p.dropout + p.weak_dropout * weakness
        draws = self._dropout_rng.random(rssi.shape)
        return (rssi < p.rx_sensitivity_dbm) | (draws < miss_probability)

    def sample(self, t: np.ndarray, rx: np.ndarray) -> np.ndarray:
        """Reported RSSI (n, m) in whole dBm at times ``t`` (n,) and positions ``rx`` (n, 3);
        NaN where the AP was not heard."""
        if not len(t):
            return np.empty((0, len(self.env.macs)))
        mean, los = self.env.mean_power(rx)
        rssi = np.rint(mean + self.shadowing_db(t, rx) + self.fading_db(los))
        rssi[self.missed(rssi)] = np.nan
        return rssi
