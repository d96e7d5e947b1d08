"""Regression in gpsd's spirit: ``driverwom evaluate --json`` on the shared datasets must give
the default and baseline rows checked in as ``tests/golden/evaluate.json``, so a change that
costs accuracy fails here instead of going unnoticed. A change meant to move the numbers
regenerates the file deliberately (``make golden``) and says so in the CHANGELOG; that is why a
change for the better fails too.

Tolerance: an error metric may move by the larger of 2 % and 0.05 m. The scoring is seeded and
deterministic on one machine; what legitimately differs elsewhere is floating-point rounding
(numpy/BLAS builds, SIMD summation order, thread counts in the least-squares and grid sums),
which moves these metres in the third decimal. A lost feature or a broken fit moves them by
decimetres. For the smaller errors (the static office points) 2 % is only a few centimetres,
too close to what rounding carried through the recursive filters can move: hence the 0.05 m
floor. Scan counts are exact (the data did not change); the no-fix count may move by 2 scans
or 2 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers.golden import GOLDEN, ROLES, SITES, pinned_rows

RELATIVE = 0.02
ABSOLUTE_M = 0.05
METRICS = ("mean_m", "median_m", "p90_m")


def deviations(site: str, role: str, want: dict, have: dict) -> list[str]:
    """Every way ``have`` strays from ``want`` beyond the tolerances, one readable line each."""
    where = f"{site} {role}"
    combination = [have[k] for k in ("model", "method", "filter")]
    if combination != [want[k] for k in ("model", "method", "filter")]:
        return [f"{where}: combination is now {'/'.join(combination)}"]
    out = [f"{where}: n {have['n']} != {want['n']}"] if have["n"] != want["n"] else []
    if abs(have["failed"] - want["failed"]) > max(2, RELATIVE * want["failed"]):
        out.append(f"{where}: failed {have['failed']} (golden {want['failed']})")
    for key in METRICS:
        if want[key] is None or have[key] is None:
            if want[key] != have[key]:
                out.append(f"{where}: {key} {have[key]} (golden {want[key]})")
            continue
        allowed = max(RELATIVE * want[key], ABSOLUTE_M)
        if abs(have[key] - want[key]) > allowed:
            out.append(f"{where}: {key} {have[key]:.3f} m (golden {want[key]:.3f} ± {allowed:.3f})")
    return out


@pytest.mark.parametrize("site", SITES)
def test_default_and_baseline_rows_match_the_golden_file(site: str, datasets: Path) -> None:
    golden = json.loads(GOLDEN.read_text())[site]
    got = pinned_rows(datasets / site)
    found = [
        line
        for role in ROLES
        if role in golden or role in got
        for line in (
            deviations(site, role, golden[role], got[role])
            if role in golden and role in got
            else [f"{site} {role}: {'no row now' if role in golden else 'a new row'}"]
        )
    ]
    assert not found, "\n".join([*found, "deliberate? regenerate with `make golden`"])


def test_the_tolerance_catches_a_decimetre_and_lets_rounding_through() -> None:
    want = {"model": "m", "method": "g", "filter": "f", "n": 100, "failed": 10}
    want |= {"mean_m": 1.5, "median_m": 2.0, "p90_m": 6.0}
    assert deviations("s", "default", want, want | {"mean_m": 1.549, "p90_m": 6.119}) == []
    worse = deviations("s", "default", want, want | {"median_m": 2.1, "failed": 13})
    assert worse == [
        "s default: failed 13 (golden 10)",
        "s default: median_m 2.100 m (golden 2.000 ± 0.050)",
    ]
    assert deviations("s", "default", want, want | {"method": "h"}) == [
        "s default: combination is now m/h/f"
    ]
