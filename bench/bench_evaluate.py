"""Cost of ``driverwom evaluate`` on the conference-room site (10 walks, leave-one-out), and
of the default combination per scan, split by stage so a slow stage is visible.

    .venv/bin/python bench/bench_evaluate.py [SITE_DIR]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from driverwom.config import load_config
from driverwom.positioning import evaluate as ev
from driverwom.positioning import grid, kalman, pathloss, trilateration
from driverwom.positioning.calibrate import calibrate
from driverwom.positioning.dataset import load_recordings

SITE = Path(sys.argv[1] if len(sys.argv) > 1 else "/work/shared/datasets/conference-room")


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def main() -> None:
    config = load_config(SITE / "config.xml")
    recordings, t_load = timed(lambda: load_recordings(config, [SITE]))
    scans = sum(len(r) for r in recordings)
    print(f"site {SITE.name}: {len(recordings)} recordings, {scans} scans, "
          f"{len(ev.combinations())} combinations")
    print(f"load          {t_load:7.2f} s  {scans / t_load:9.0f} scans/s")

    fits, t_cal = timed(lambda: [calibrate(config, recordings[:i] + recordings[i + 1:])
                                 for i in range(len(recordings))])
    print(f"calibrate x{len(recordings):<2} {t_cal:7.2f} s  (leave-one-out fits)")

    # the default combination, stage by stage, on every walk with its leave-one-out fit
    anchors = np.array([ap.position for ap in config.aps])
    t_dist = t_solve = t_filter = 0.0
    for rec, fit in zip(recordings, fits, strict=True):
        site = fit.apply(config)
        if ev.DEFAULT.method == ev.GRID_METHOD:  # RSSI straight into the filter
            link = pathloss.LinkBudget(site, ev.DEFAULT.model)
            params = {} if fit.offset_sd_db is None else {"offset_sd_db": fit.offset_sd_db}
            _, dt = timed(lambda r=rec, k=link, p=params: grid.grid_batch(
                k, anchors, r.timestamps, r.rssi, r.freq, **p))
            t_filter += dt
            continue
        (d, sigma), dt = timed(lambda r=rec, s=site: pathloss.distances(
            s, ev.DEFAULT.model, r.rssi, r.freq))
        t_dist += dt
        batch, dt = timed(lambda d=d, s=sigma: trilateration.solve_batch(
            ev.DEFAULT.method, anchors, d, 2, s))
        t_solve += dt
        if ev.DEFAULT.filter in ev.FIX_FILTERS:
            _, dt = timed(lambda r=rec, b=batch: kalman.filter_batch(
                ev.DEFAULT.filter, r.timestamps, b.positions, b.cov))
        else:
            _, dt = timed(lambda r=rec, d=d, s=sigma: kalman.filter_batch(
                ev.DEFAULT.filter, r.timestamps, anchors=anchors, d=d, sigma=s))
        t_filter += dt
    per_scan = (t_dist + t_solve + t_filter) / scans * 1e6
    print(f"default {ev.DEFAULT.label}: {per_scan:.0f} us/scan = distances "
          f"{t_dist / scans * 1e6:.1f} + {ev.DEFAULT.method} {t_solve / scans * 1e6:.1f} + "
          f"{ev.DEFAULT.filter} {t_filter / scans * 1e6:.1f} us  "
          f"({scans / (t_dist + t_solve + t_filter):.0f} scans/s)")

    # evaluate's fix-fed Kalman rows: in lockstep, as evaluate runs them, against one filterpy
    # filter per row (the per-scan reference), on the longest walk
    rec, fit = max(zip(recordings, fits, strict=True), key=lambda pair: len(pair[0]))
    site = fit.apply(config)
    distances = {}
    fixes = []
    for c in ev.combinations():
        if c.filter in ev.FIX_FILTERS:
            if c.model not in distances:
                distances[c.model] = pathloss.distances(site, c.model, rec.rssi, rec.freq)
            d, sigma = distances[c.model]
            fixes.append(trilateration.solve_batch(c.method, anchors, d, 2, sigma))
    _, t_rows = timed(lambda: [kalman.filter_batch("kalman", rec.timestamps, f.positions, f.cov)
                               for f in fixes])
    _, t_lock = timed(lambda: kalman.kalman_lockstep(
        rec.timestamps, np.stack([f.positions[:, :2] for f in fixes]),
        np.stack([f.cov[:, :2, :2] for f in fixes])))
    m = len(rec)
    print(f"{len(fixes)} kalman rows on {Path(rec.path).name} ({m} scans): lockstep "
          f"{t_lock / m * 1e6:.0f} us/scan for all ({t_lock / m / len(fixes) * 1e6:.1f} us a "
          f"row-scan), filterpy row by row {t_rows / m / len(fixes) * 1e6:.0f} us a row-scan: "
          f"{t_rows / t_lock:.1f}x")

    jobs = ev.available_cpus()  # what the CLI uses by default
    result, t_all = timed(lambda: ev.evaluate(config, recordings, cv="leave-one-out", jobs=jobs))
    rows = {r.combination: r for r in result.aggregate()}
    print(f"whole evaluate {t_all:6.2f} s  {scans / t_all:9.0f} scans/s  "
          f"({scans * len(rows) / t_all:.0f} scan-combinations/s, {jobs} worker process(es))")
    print(f"filters' share: default filter alone is {t_filter / t_all:.0%} of the whole run; "
          f"the whole run costs {t_all / (t_dist + t_solve + t_filter):.1f}x the default "
          f"combination")
    print(ev.summary(list(rows.values())))


if __name__ == "__main__":
    main()
