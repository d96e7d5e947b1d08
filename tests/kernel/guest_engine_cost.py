"""In the guest: what one update of the default positioning engine costs on this CPU.

Prints one JSON object (median and p90 ms per scan) for partial scans like the kernel's (about
half the APs per row), so the daemon scenario can say how much of a 100 ms period it takes.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

from driverwom.config import load_config
from driverwom.positioning.blas import one_blas_thread
from driverwom.positioning.engine import Engine
from driverwom.scan import Reading, Scan

WARM_UP, TIMED = 10, 100


def main() -> None:
    one_blas_thread()  # as the daemon does
    site = load_config(sys.argv[1])
    engine = Engine(site)
    macs = site.macs()
    took = []
    start = time.time()
    for i in range(WARM_UP + TIMED):
        readings = tuple(
            Reading(mac, -40.0 - (i + k) % 5, 2_437_000_000, "", 0.05)
            for k, mac in enumerate(macs)
            if (i + k) % 2 == 0
        )
        before = time.perf_counter()
        engine.update(Scan(start + i * 0.1, readings))
        took.append(time.perf_counter() - before)
    timed = sorted(took[WARM_UP:])
    print(
        json.dumps(
            {
                "median_ms": statistics.median(timed) * 1e3,
                "p90_ms": timed[int(0.9 * (len(timed) - 1))] * 1e3,
            }
        )
    )


if __name__ == "__main__":
    main()
