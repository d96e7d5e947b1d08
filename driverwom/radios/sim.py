"""``-w sim[:scenario[,key=value...]]``: the simulated radio, paced and stamped like a real one.

Downstream nothing can tell it from nl80211: one ``Scan`` per period on absolute deadlines,
wall-clock timestamps, the configured APs' MACs, SSIDs, channel frequencies and small cache
ages. The receiver's true position at each scan can be written alongside (``truth_path``) in
the ``<rec>.truth.csv`` format, so a live simulated run is scored like a real recording.
The text after ``sim:`` is described in ``driverwom.sim.spec`` (e.g. ``sim:hallway,seed=3``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np

from ..config import SiteConfig
from ..scan import Scan
from ..sim.simulator import Simulator
from ..sim.truth import TruthWriter
from .base import DEFAULT_PERIOD_S, Pacer, Radio


class SimRadio(Radio):
    name = "sim"

    def __init__(
        self,
        config: SiteConfig,
        arg: str = "",
        period: float = DEFAULT_PERIOD_S,
        seed: int | None = None,
        truth_path: str | None = None,
    ) -> None:
        super().__init__(config, period)
        self.simulator = Simulator(config, arg, seed=seed, period=period)
        self.truth = TruthWriter(truth_path) if truth_path else None
        self._start: float | None = None  # monotonic time of the first scan: scenario time 0

    def scans(self, stop: threading.Event) -> Iterator[Scan]:
        pacer = Pacer(self.period, stop)
        while pacer.wait():
            stamp = time.time()
            now = time.monotonic()
            if self._start is None:
                self._start = now
            rx, rssi = self.simulator.run(np.array([now - self._start]))
            if self.truth is not None:
                self.truth.write([(stamp, *rx[0].tolist())])
            yield self.simulator.scans(np.array([stamp]), rssi)[0]

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()
