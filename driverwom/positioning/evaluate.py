"""The Matlab scripts of appendix D as a library: score every path-loss model x trilateration
method x filter on recordings with ground truth.

For each recording the RSSI is turned into distances once per model (``pathloss.distances``,
vectorised), every method solves all scans at once (``trilateration.solve_batch``), and only the
filters walk the scans one by one (they are recursive). Errors are horizontal (x, y), as the
datasets' truth is.

Counting, per row of ``n`` scans:

* ``failed`` - scans without a position. For ``raw`` rows: the solver gave no fix (too few APs,
  out of reach, degenerate, ...); ``out_of_reach`` counts the report's own failure kind apart.
  For filtered rows: scans where the filter had no estimate yet (before its first fix). A filter
  coasting on its prediction through scans without a usable fix DOES give a position there and
  it is scored like any other; the report's "null positions using Kalman" are the same count.
* ``mean_m``/``median_m``/``p90_m`` - over the scans that have a position (the report averaged
  failures in as zero error, which flatters the method that fails most; we do not).
* the aggregate pools every scan of every recording (a long walk weighs more than a short one).

Calibration never sees the recording it scores: ``calibrate_on`` recordings are fitted and left
out of scoring, ``cv="leave-one-out"`` fits on all the others per recording, ``cv=K`` (k-fold)
on the other folds. The ``baseline`` row is the plain method the issue sets as the bar: one
pooled log-distance fit for all APs (``log-distance-global``, same calibration data) plus
unfiltered textbook Gauss-Newton (``plain-gauss-newton``: unweighted, no outlier handling); it
needs calibration data (or a calibrated config). The row after the default is the same model
with the weighted, robust ``gauss-newton``, so the table shows what the solver alone gains
and what the filter adds on top.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import SiteConfig
from ..errors import DriverWomError
from . import (
    DEFAULT_FILTER,
    DEFAULT_METHOD,
    DEFAULT_MODEL,
    FIX_DEFAULT_METHOD,
    grid,
    kalman,
    pathloss,
    trilateration,
)
from .blas import one_blas_thread
from .calibrate import Calibration, calibrate
from .dataset import Recording
from .filters import FILTERS, GRID_METHOD
from .radiomap import learn, site_map

BASELINE_MODEL = pathloss.GLOBAL_MODEL
BASELINE_METHOD = trilateration.PLAIN_GAUSS_NEWTON
FIX_FILTERS = ("kalman",)  # filters fed with a method's fixes (run by kalman_lockstep)
DISTANCE_FILTERS = ("ekf-rssi",)  # filters fed with the distances (a method only starts them)
CV_CHOICES = ("auto", "none", "leave-one-out")


@dataclass(frozen=True)
class Combination:
    model: str
    method: str
    filter: str

    @property
    def label(self) -> str:
        return f"{self.model} / {self.method} / {self.filter}"


DEFAULT = Combination(DEFAULT_MODEL, DEFAULT_METHOD, DEFAULT_FILTER)
BASELINE = Combination(BASELINE_MODEL, BASELINE_METHOD, "raw")
# the baseline with this project's weighted, robust Gauss-Newton: what weights from the
# log-normal model and outlier handling alone gain over the plain method
ROBUST_BASELINE = Combination(BASELINE_MODEL, FIX_DEFAULT_METHOD, "raw")
# appendix D's four: both models x the report's two methods, Kalman-filtered
REPORT_COMBINATIONS = tuple(
    Combination(model, method, "kalman")
    for model in ("log-distance", "itu")
    for method in ("coordinate-free", "linear")
)


@dataclass
class Track:
    """One combination on one recording: what was estimated, scan for scan."""

    combination: Combination
    positions: np.ndarray  # (m, 2), NaN = no position
    errors: np.ndarray  # (m,) horizontal metres, NaN = no position
    raw_positions: np.ndarray  # (m, 2) the method's unfiltered fixes (the same for raw rows)
    out_of_reach: int = 0  # raw rows only: the report's failure kind


@dataclass(frozen=True)
class Row:
    combination: Combination
    n: int
    failed: int
    mean_m: float
    median_m: float
    p90_m: float
    out_of_reach: int = 0

    @classmethod
    def of(cls, combination: Combination, errors: np.ndarray, out_of_reach: int = 0) -> Row:
        scored = errors[np.isfinite(errors)]
        stats = (
            (np.mean(scored), np.median(scored), np.percentile(scored, 90))
            if len(scored)
            else (np.nan, np.nan, np.nan)
        )
        return cls(
            combination,
            len(errors),
            int(len(errors) - len(scored)),
            *(float(s) for s in stats),
            out_of_reach,
        )

    def to_json(self) -> dict:
        c = self.combination
        row: dict = {
            "model": c.model,
            "method": c.method,
            "filter": c.filter,
            "n": self.n,
            "failed": self.failed,
            "out_of_reach": self.out_of_reach,
        }
        for key in ("mean_m", "median_m", "p90_m"):
            value = getattr(self, key)
            row[key] = round(value, 4) if np.isfinite(value) else None
        if c == DEFAULT:
            row["default"] = True
        if c == BASELINE:
            row["baseline"] = True
        return row


@dataclass
class RecordingResult:
    recording: Recording
    calibrated_on: tuple[str, ...]  # recording paths; empty = the config's own parameters
    tracks: list[Track] = field(default_factory=list)

    def rows(self) -> list[Row]:
        return [Row.of(t.combination, t.errors, t.out_of_reach) for t in self.tracks]

    def track(self, combination: Combination) -> Track | None:
        return next((t for t in self.tracks if t.combination == combination), None)


@dataclass
class Evaluation:
    results: list[RecordingResult]

    def aggregate(self) -> list[Row]:
        pooled: dict[Combination, list[Track]] = {}
        for result in self.results:
            for track in result.tracks:
                pooled.setdefault(track.combination, []).append(track)
        return [
            Row.of(c, np.concatenate([t.errors for t in ts]), sum(t.out_of_reach for t in ts))
            for c, ts in pooled.items()
        ]

    def to_json(self) -> dict:
        return {
            "aggregate": [row.to_json() for row in self.aggregate()],
            "recordings": [
                {
                    "path": r.recording.path,
                    "scans": len(r.recording),
                    "static": r.recording.static,
                    "calibrated_on": list(r.calibrated_on),
                    "rows": [row.to_json() for row in r.rows()],
                }
                for r in self.results
            ],
        }


def combinations() -> list[Combination]:
    """The baseline, the default and the baseline solved by the robust Gauss-Newton first,
    then appendix D's table for the report's two models (ITU and per-AP log-distance) x every
    method x (raw, kalman).

    A filter that takes the distances rather than the fixes (``ekf-rssi``) uses a method only
    to start; its results barely depend on which, and it is among the costliest stages, so it
    is run once, on per-AP log-distance, started by ``FIX_DEFAULT_METHOD``. The grid filter
    (``bayes-grid``, method ``grid``) is the costliest row of all, so it runs on the default
    model only (``evaluate(wanted=...)`` scores it on the others). The global model appears
    only in these first three rows: repeating the table for it would double the cost."""
    table = [
        Combination(model, method, filt)
        for model in ("itu", "log-distance")
        for method in trilateration.METHODS
        if method != BASELINE_METHOD
        for filt in FILTERS
        if filt in ("raw", *FIX_FILTERS)
        or (filt in DISTANCE_FILTERS and method == FIX_DEFAULT_METHOD and model == "log-distance")
    ]
    return [BASELINE, DEFAULT, ROBUST_BASELINE, *table]


def horizontal_errors(positions: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(positions[:, :2] - truth[:, :2], axis=1)


def _filtered(
    filt: str,
    rec: Recording,
    fixes: trilateration.BatchResult,
    anchors: np.ndarray,
    d: np.ndarray,
    sigma: np.ndarray,
    method: str,
) -> np.ndarray:
    """A raw or distance-fed row; the fix-fed rows go through ``_fix_filtered``."""
    if filt == "raw":
        return fixes.positions[:, :2]
    positions, _ = kalman.filter_batch(
        filt, rec.timestamps, anchors=anchors, d=d, sigma=sigma, init_method=method
    )
    return positions


def _fix_filtered(rec: Recording, fixes: Sequence[trilateration.BatchResult]) -> np.ndarray:
    """Every fix-fed row of the recording (every model x method, FIX_FILTERS being the
    Kalman filter alone) stepped through the scans together: one numpy step for all rows
    instead of one filterpy step each, which was half of the evaluation."""
    positions, _ = kalman.kalman_lockstep(
        rec.timestamps,
        np.stack([f.positions[:, :2] for f in fixes]),
        np.stack([f.cov[:, :2, :2] for f in fixes]),
    )
    return positions


def evaluate_recording(
    rec: Recording,
    config: SiteConfig,
    wanted: Sequence[Combination],
    offset_sd_db: float | None = None,
    map_recordings: Sequence[Recording] = (),
) -> list[Track]:
    """Tracks of ``wanted`` on ``rec``; ``config`` carries the (calibrated) per-AP and global
    parameters (no baseline track without a global fit), ``offset_sd_db`` the receiver offset
    spread calibration measured (for the grid on the models it fitted), ``map_recordings`` the
    calibration recordings the default model's grid learns its radio map from (none: the
    config's ``<RadioMap>``, which ``calibrate`` learnt against ``DEFAULT_MODEL``). The map is
    part of the default, as ``calibrate`` writes it; the other models' grid rows go without."""
    anchors = np.array([ap.position for ap in config.aps])
    solver = trilateration.Trilaterator(anchors, 2)  # keeps each heard-AP subset's geometry
    tracks: list[Track] = []
    fix_fed: list[tuple[Track, trilateration.BatchResult]] = []  # positions after the loop
    by_model: dict[str, list[Combination]] = {}
    for c in wanted:
        if c in (BASELINE, ROBUST_BASELINE) and config.pathloss is None:
            continue  # uncalibrated: there is no global fit to be the baseline
        by_model.setdefault(c.model, []).append(c)
    for model, combos in by_model.items():
        link = pathloss.LinkBudget(config, model)
        radio_map = None
        if any(c.method == GRID_METHOD for c in combos):
            if not map_recordings:
                radio_map = site_map(config, model)
            elif model == DEFAULT_MODEL:
                radio_map = learn(link, map_recordings)
        for c in combos:
            if c.method != GRID_METHOD:
                continue
            positions, _ = grid.grid_batch(
                link,
                anchors,
                rec.timestamps,
                rec.rssi,
                rec.freq,
                radio_map=radio_map,
                offset_sd_db=grid.offset_prior_sd(offset_sd_db, model),
            )
            tracks.append(
                Track(
                    combination=c,
                    positions=positions,
                    errors=horizontal_errors(positions, rec.truth),
                    raw_positions=np.full_like(positions, np.nan),
                )
            )
        combos = [c for c in combos if c.method != GRID_METHOD]
        if not combos:
            continue
        d, sigma = link.distances(rec.rssi, rec.freq)
        fixes: dict[str, trilateration.BatchResult] = {}
        for c in combos:
            if c.method not in fixes:
                fixes[c.method] = solver.solve(c.method, d, sigma=sigma)
            batch = fixes[c.method]
            if c.filter in FIX_FILTERS:
                track = Track(
                    combination=c,
                    positions=np.empty((0, 2)),
                    errors=np.empty(0),
                    raw_positions=batch.positions[:, :2],
                )
                fix_fed.append((track, batch))
                tracks.append(track)
                continue
            positions = _filtered(c.filter, rec, batch, anchors, d, sigma, c.method)
            reach = sum(r == trilateration.OUT_OF_REACH for r in batch.reasons)
            tracks.append(
                Track(
                    combination=c,
                    positions=positions,
                    errors=horizontal_errors(positions, rec.truth),
                    raw_positions=batch.positions[:, :2],
                    out_of_reach=reach if c.filter == "raw" else 0,
                )
            )
    if fix_fed:
        filtered = _fix_filtered(rec, [batch for _, batch in fix_fed])
        for (track, _), positions in zip(fix_fed, filtered, strict=True):
            track.positions = positions
            track.errors = horizontal_errors(positions, rec.truth)
    return tracks


def calibration_plan(
    recordings: Sequence[Recording], calibrate_on: Sequence[Recording], cv: str
) -> list[tuple[Recording, list[Recording]]]:
    """(recording to score, recordings to calibrate on) pairs; never the scored one itself."""
    if calibrate_on:
        held = {str(Path(r.path).resolve()) for r in calibrate_on}
        scored = [r for r in recordings if str(Path(r.path).resolve()) not in held]
        if not scored:
            raise DriverWomError("every recording to evaluate is also in --calibrate-on")
        return [(r, list(calibrate_on)) for r in scored]
    if cv == "auto":
        cv = "leave-one-out" if len(recordings) > 1 else "none"
    if cv == "none":
        return [(r, []) for r in recordings]
    if cv == "leave-one-out":
        folds = len(recordings)
    else:
        try:
            folds = int(cv)
        except ValueError:
            raise DriverWomError(
                f"--cv {cv!r}: expected one of {', '.join(CV_CHOICES)} or a fold count K"
            ) from None
    if not 2 <= folds <= len(recordings):
        raise DriverWomError(
            f"--cv {cv}: needs 2 to {len(recordings)} folds for {len(recordings)} recordings"
        )
    fold_of = [i % folds for i in range(len(recordings))]
    return [
        (r, [o for o, g in zip(recordings, fold_of, strict=True) if g != fold_of[i]])
        for i, r in enumerate(recordings)
    ]


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def evaluate(
    config: SiteConfig,
    recordings: Sequence[Recording],
    calibrate_on: Sequence[Recording] = (),
    cv: str = "auto",
    wanted: Sequence[Combination] | None = None,
    progress: Callable[[int], None] | None = None,
    jobs: int = 1,
) -> Evaluation:
    """Score ``wanted`` (default: every combination) on ``recordings``; ``progress(k)`` is
    called after each recording's k combinations.

    The filters are recursive, one scan after the other, and so are most of the cost; with
    ``jobs`` > 1 the recordings are scored in that many worker processes (results identical,
    in the same order)."""
    with one_blas_thread():
        return _evaluate(
            config, recordings, calibrate_on, cv, list(wanted or combinations()), progress, jobs
        )


def _evaluate(
    config: SiteConfig,
    recordings: Sequence[Recording],
    calibrate_on: Sequence[Recording],
    cv: str,
    wanted: list[Combination],
    progress: Callable[[int], None] | None,
    jobs: int,
) -> Evaluation:
    plan = calibration_plan(recordings, calibrate_on, cv)
    # a calibration several recordings share (--calibrate-on, k-fold) is fitted once here;
    # each leave-one-out fold's own one in the worker that scores it, in parallel
    trains = {_key(train): train for _, train in plan}
    uses = Counter(_key(train) for _, train in plan)
    shared = {
        key: calibrate(config, train) for key, train in trains.items() if key and uses[key] > 1
    }
    tasks = [(rec, config, train, shared.get(_key(train)), wanted) for rec, train in plan]

    def done(tracks: list[Track]) -> list[Track]:
        if progress:
            progress(len(wanted))
        return tracks

    if jobs > 1 and len(tasks) > 1:
        longest_first = sorted(range(len(tasks)), key=lambda i: -len(tasks[i][0]))
        with ProcessPoolExecutor(
            max_workers=min(jobs, len(tasks)), initializer=one_blas_thread
        ) as pool:
            futures = {i: pool.submit(_score, *tasks[i]) for i in longest_first}
            for future in as_completed(futures.values()):
                done(future.result())
            all_tracks = [futures[i].result() for i in range(len(tasks))]
    else:
        all_tracks = [done(_score(*task)) for task in tasks]
    return Evaluation(
        [
            RecordingResult(rec, _key(train), tracks)
            for (rec, _, train, *_), tracks in zip(tasks, all_tracks, strict=True)
        ]
    )


def _key(train: Sequence[Recording]) -> tuple[str, ...]:
    return tuple(r.path for r in train)


def _score(
    rec: Recording,
    config: SiteConfig,
    train: Sequence[Recording],
    calibration: Calibration | None,
    wanted: Sequence[Combination],
) -> list[Track]:
    """``rec``'s tracks with the parameters calibrated on ``train`` (``calibration`` if it was
    fitted already; none: the config's own)."""
    measured = config.rx_offset_sd_db  # a config written by calibrate
    if train:
        calibration = calibration or calibrate(config, train)
        config = calibration.apply(config)
        if calibration.offset_sd_db is not None:
            measured = calibration.offset_sd_db
    return evaluate_recording(rec, config, wanted, measured, train)


def _cell(value: float) -> str:
    return f"{value:8.2f}" if np.isfinite(value) else f"{'-':>8}"


def format_table(rows: Sequence[Row], title: str) -> str:
    """Appendix D's numbers as one table: fixes computed / out of reach out of N, then the
    errors. ``*`` marks the default combination, ``b`` the baseline."""
    header = (
        f"  {'model':<22} {'method':<18} {'filter':<10} {'fixes':>11} {'reach':>6} "
        f"{'mean m':>8} {'median m':>8} {'p90 m':>8}"
    )
    lines = [title, header]
    for row in rows:
        c = row.combination
        mark = "*" if c == DEFAULT else "b" if c == BASELINE else " "
        fixes = f"{row.n - row.failed}/{row.n}"
        reach = str(row.out_of_reach) if c.filter == "raw" else ""
        lines.append(
            f"{mark} {c.model:<22} {c.method:<18} {c.filter:<10} {fixes:>11} {reach:>6} "
            f"{_cell(row.mean_m)} {_cell(row.median_m)} {_cell(row.p90_m)}"
        )
    return "\n".join(lines)


def summary(rows: Sequence[Row]) -> str:
    """The one line that answers "is the default better than the plain baseline?"."""
    by = {r.combination: r for r in rows}
    default, base = by.get(DEFAULT), by.get(BASELINE)
    if default is None:
        return f"default {DEFAULT.label}: not evaluated"
    text = (
        f"default {DEFAULT.label}: mean {default.mean_m:.2f} m, median "
        f"{default.median_m:.2f} m, p90 {default.p90_m:.2f} m"
    )
    if base is None:
        return text + " (no baseline: it needs calibration data, --calibrate-on or --cv)"
    return (
        text + f" | baseline: mean {base.mean_m:.2f} m, median {base.median_m:.2f} m, "
        f"p90 {base.p90_m:.2f} m"
    )


def with_default_first(rows: Sequence[Row]) -> list[Row]:
    """Rows in a stable reading order: baseline, default, then the rest as evaluated."""
    return sorted(rows, key=lambda r: (r.combination != BASELINE, r.combination != DEFAULT))


__all__ = [
    "BASELINE",
    "DEFAULT",
    "REPORT_COMBINATIONS",
    "Combination",
    "Evaluation",
    "RecordingResult",
    "Row",
    "Track",
    "calibration_plan",
    "combinations",
    "evaluate",
    "evaluate_recording",
    "format_table",
    "summary",
]
