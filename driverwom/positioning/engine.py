"""The per-scan positioning path: Scan -> distances -> fix -> filtered estimate -> zone.

The daemon calls ``Engine.update`` once per scan (10 Hz); everything that does not change per
scan (path-loss model per AP, anchor matrix, MAC -> column map, filter) is built once here, so
a scan costs a row of the same vectorised code ``evaluate`` runs on whole recordings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import SiteConfig
from ..scan import Scan
from .filters import GRID_METHOD, RSSI_FILTERS, check_pair, filter_class
from .grid import offset_prior_sd
from .pathloss import LinkBudget
from .radiomap import site_map
from .trilateration import METHODS as TRILATERATION_METHODS
from .trilateration import Trilaterator
from .zones import zone_of

METHODS = (*TRILATERATION_METHODS, GRID_METHOD)  # every method the Engine accepts


@dataclass(frozen=True)
class Estimate:
    """One scan's answer. ``fix`` is True when x, y hold a usable position: a fresh fix, or the
    filter's prediction when the scan gave none (then ``reason`` says why). x, y, z are NaN
    when unknown (z always in 2-D: the receiver height is not observable from coplanar APs)."""

    timestamp: float
    fix: bool
    x: float
    y: float
    z: float
    cov: np.ndarray  # (2, 2) m^2, NaN when unknown
    method: str
    aps: tuple[str, ...]  # MACs of the configured APs heard in this scan
    zone: str | None
    reason: str


class Engine:
    """``Engine(site, model, method, filter, dim)``; None picks the package's ``DEFAULT_*``.

    The "grid" method goes with the "bayes-grid" filter only (it is that filter's own, no
    trilateration), every trilateration method with the other filters. A default that does
    not go with the other, chosen half gives way to it (so a CLI passing its defaults along
    works): ``method="linear"`` alone runs linear + "kalman", ``filter="kalman"`` alone
    ``FIX_DEFAULT_METHOD`` + "kalman". ``label`` (and each ``Estimate.method``) says what runs.
    """

    def __init__(
        self,
        site: SiteConfig,
        model: str | None = None,
        method: str | None = None,
        filter: str | None = None,
        dim: int = 2,
        **filter_params,
    ) -> None:
        from . import DEFAULT_FILTER, DEFAULT_METHOD, DEFAULT_MODEL, FIX_DEFAULT_METHOD

        self.site = site
        self.model = model or DEFAULT_MODEL
        method, filter = method or DEFAULT_METHOD, filter or DEFAULT_FILTER
        grid_filter = filter in RSSI_FILTERS
        if (method == GRID_METHOD) != grid_filter:  # one half is the default: it gives way
            if method == DEFAULT_METHOD and not grid_filter:
                method = FIX_DEFAULT_METHOD
            elif filter == DEFAULT_FILTER and grid_filter:
                filter = "kalman"
        self.method, self.filter_name = method, filter
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}, expected one of {METHODS}")
        check_pair(self.method, self.filter_name)
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        if self.filter_name != "raw" and dim != 2:
            raise ValueError("the filters track x, y: use dim=2 or filter='raw'")
        self.dim = dim
        self.link = LinkBudget(site, self.model)
        self.anchors = self.link.anchors
        self.column = {ap.mac: j for j, ap in enumerate(site.aps)}
        self.trilaterator = Trilaterator(self.anchors, dim)
        self.filter = self._make_filter(filter_params)
        self.label = (
            self.method
            if self.filter_name == "raw"
            else self.filter_name
            if self.method == GRID_METHOD
            else f"{self.method}+{self.filter_name}"
        )

    def _make_filter(self, params: dict):
        cls = filter_class(self.filter_name)  # imports filterpy only for the Kalman filters
        if self.filter_name == "ekf-rssi":
            return cls(self.anchors, init_method=self.method, **params)
        if self.filter_name in RSSI_FILTERS:  # with what calibration learnt, if the site has it
            params.setdefault(
                "offset_sd_db", offset_prior_sd(self.site.rx_offset_sd_db, self.model)
            )
            if "radio_map" not in params:
                params["radio_map"] = site_map(self.site, self.model)
            return cls(self.link, self.anchors, **params)
        return None if cls is None else cls(**params)

    def _row(self, scan: Scan) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        n = len(self.site.aps)
        rssi = np.full((1, n), np.nan)
        freq = np.full((1, n), np.nan)
        for reading in scan.readings:  # a MAC read twice: the later reading counts
            j = self.column.get(reading.mac)
            if j is not None and math.isfinite(reading.rssi_dbm):
                rssi[0, j] = reading.rssi_dbm
                freq[0, j] = reading.freq_hz
        heard = tuple(self.site.aps[j].mac for j in np.flatnonzero(np.isfinite(rssi[0])))
        return rssi, freq, heard

    def update(self, scan: Scan) -> Estimate:
        rssi, freq, heard = self._row(scan)
        t = scan.timestamp
        if self.method == GRID_METHOD:
            pos, cov = self.filter.update(t, rssi[0], freq[0])
            return self._estimate(t, pos, np.nan, cov, heard, self.filter.status)
        d, sigma = self.link.distances(rssi, freq)
        if self.filter_name == "ekf-rssi":
            pos, cov = self.filter.update(t, d[0], sigma[0])
            return self._estimate(t, pos, np.nan, cov, heard, self.filter.status)
        res = self.trilaterator.solve(self.method, d, sigma=sigma)
        ok, why = bool(res.ok[0]), res.reasons[0]
        if self.filter is None:
            z = res.positions[0, 2] if self.dim == 3 else np.nan
            return self._estimate(t, res.positions[0, :2], z, res.cov[0, :2, :2], heard, why)
        pos, cov = self.filter.update(
            t, res.positions[0] if ok else None, res.cov[0] if ok else None
        )
        if ok:
            reason = self.filter.status
        else:
            reason = f"predicted: {why}" if self.filter.initialised else why
        return self._estimate(t, pos, np.nan, cov, heard, reason)

    def _estimate(self, t, pos, z, cov, heard, reason) -> Estimate:
        x, y = float(pos[0]), float(pos[1])
        fix = math.isfinite(x) and math.isfinite(y)
        zone = zone_of(self.site, x, y) if fix else None
        return Estimate(
            t,
            fix,
            x,
            y,
            float(z),
            np.asarray(cov, dtype=float),
            self.label,
            heard,
            zone.name if zone else None,
            reason,
        )
