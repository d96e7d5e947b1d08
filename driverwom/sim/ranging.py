"""Simulated Wi-Fi RTT (802.11mc fine timing measurement): the ranges a card reports.

Real FTM ranges are not true distances, and a simulator that gave true distances would let a
positioning method pass here that fails on every real site. What the card reports, per AP
that answers FTM and is in reach, in only some of the scans (a burst per AP takes longer than
a scan, and some bursts fail outright):

    true 3-D distance + the AP's bias + noise [+ a multipath outlier | an absurd value]

with the bias constant per AP (the config's ``<FTM bias=>``, else drawn once from
``SimParams.ftm_bias_*``), the noise normal (``<FTM sd=>``, else ``ftm_noise_m``), outliers
always long (a later, stronger path; exponential excess) and the reported ``std_m`` small and
unrelated to the real error, as a card's own burst spread is. The round-trip time is the
reported distance's, the FTM frames' RSSI the link budget's mean power.

Every ingredient has its own generator, drawn for every AP in every row whether ranged or
not, so the ranges do not depend on how a run is cut into blocks, and the RSSI streams of
``channel`` are never touched: the same seed gives the same RSSI with ranging on or off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import FtmParams, SiteConfig
from ..scan import Range
from .environment import RadioEnvironment
from .params import SimParams

SPEED_OF_LIGHT_M_S = 299_792_458.0
FTMS_PER_BURST = 8  # frames asked for per burst (nl80211's ftms_per_burst); each may fail
FRAME_SUCCESS = 0.9  # chance a frame of the burst is answered and timed
REPORTED_SPREAD = 0.5  # log-normal sigma of the reported std_m about its median


def _given(value: float | None, default: float) -> float:
    return default if value is None else value


def ranged_aps(config: SiteConfig, params: SimParams) -> np.ndarray:
    """Which APs (m,) answer FTM under ``params.ftm``."""
    if params.ftm == "all":
        return np.ones(len(config.aps), bool)
    if params.ftm == "none":
        return np.zeros(len(config.aps), bool)
    return np.array([ap.ftm is not None for ap in config.aps], bool)


@dataclass(frozen=True)
class RangeDraws:
    """The ranges of n rows to m APs: NaN distance = not ranged in that row."""

    distance_m: np.ndarray  # (n, m)
    std_m: np.ndarray  # (n, m)
    rssi_dbm: np.ndarray  # (n, m)
    successes: np.ndarray  # (n, m) int
    age_s: np.ndarray  # (n, m)

    def __getitem__(self, rows: slice) -> RangeDraws:
        return RangeDraws(
            self.distance_m[rows],
            self.std_m[rows],
            self.rssi_dbm[rows],
            self.successes[rows],
            self.age_s[rows],
        )

    def ranges(self, macs: list[str]) -> list[tuple[Range, ...]]:
        """One tuple of ``Range`` per row, in AP order, rounded as a card reports them."""
        out = []
        distance_m = np.round(self.distance_m, 3)
        columns = zip(
            distance_m.tolist(),
            np.round(self.std_m, 3).tolist(),
            np.rint(distance_m * 2 / SPEED_OF_LIGHT_M_S * 1e12).tolist(),
            self.rssi_dbm.tolist(),
            self.successes.tolist(),
            np.round(self.age_s, 3).tolist(),
            strict=True,
        )
        for distance, std, rtt, rssi, successes, age in columns:
            out.append(
                tuple(
                    Range(macs[j], d, std[j], rtt[j], rssi[j], FTMS_PER_BURST, successes[j], age[j])
                    for j, d in enumerate(distance)
                    if d == d  # not NaN
                )
            )
        return out


class Ranging:
    """The FTM initiator of one simulated receiver; ``sample`` continues across calls."""

    def __init__(
        self,
        env: RadioEnvironment,
        seed_sequence: np.random.SeedSequence,
        period: float,
    ) -> None:
        self.env = env
        self.params = p = env.params
        self.period = period
        aps = env.config.aps
        self.answers = ranged_aps(env.config, p)
        bias_rng, *rngs = (np.random.default_rng(s) for s in seed_sequence.spawn(8))
        drawn = bias_rng.uniform(p.ftm_bias_min_m, p.ftm_bias_max_m, len(aps)).tolist()
        given = [ap.ftm or FtmParams() for ap in aps]
        self.bias_m = np.array([_given(f.bias, b) for f, b in zip(given, drawn, strict=True)])
        self.noise_m = np.array([_given(f.sd, p.ftm_noise_m) for f in given])
        (
            self._when_rng,
            self._noise_rng,
            self._kind_rng,
            self._excess_rng,
            self._std_rng,
            self._frames_rng,
            self._age_rng,
        ) = rngs

    def sample(self, rx: np.ndarray) -> RangeDraws:
        """The ranges reported at receiver positions ``rx`` (n, 3), one row each."""
        p = self.params
        shape = (len(rx), len(self.env.macs))
        when = self._when_rng.random(shape)
        noise = self._noise_rng.standard_normal(shape)
        kind = self._kind_rng.random(shape)
        excess = self._excess_rng.random(shape)
        spread = self._std_rng.standard_normal(shape)
        successes = self._frames_rng.binomial(FTMS_PER_BURST, FRAME_SUCCESS, shape)
        age = self._age_rng.uniform(0, self.period, shape)

        power, _ = self.env.mean_power(rx)
        distance = self.env.distances(rx) + self.bias_m + noise * self.noise_m
        outlier = (kind >= p.ftm_absurd) & (kind < p.ftm_absurd + p.ftm_outlier)
        # the same uniform draw gives either kind of excess, by inversion
        distance = np.where(outlier, distance - p.ftm_outlier_m * np.log1p(-excess), distance)
        distance = np.where(kind < p.ftm_absurd, excess * p.ftm_absurd_max_m, distance)
        ranged = (
            self.answers
            & (power >= p.rx_sensitivity_dbm)  # out of reach: no answer at all
            & (when < p.ftm_rate)
            & (successes > 0)
        )
        return RangeDraws(
            distance_m=np.where(ranged, distance, np.nan),
            std_m=p.ftm_std_m * np.exp(REPORTED_SPREAD * spread),
            rssi_dbm=np.rint(power),
            successes=successes,
            age_s=age,
        )
