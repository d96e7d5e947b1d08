"""Wi-Fi RTT sidecars, ``<rec>.rtt.csv``: the FTM ranges measured beside a recording's scans.

Listings B.1 and B.2 have no room for ranges, and the 2008 readers must keep reading our
recordings, so ranges live in a file of their own (the shared datasets' format)::

    timestamp,mac,distance_m,std_m
    1664550000.000000,02:00:5E:00:00:01,7.836,0.072

one row per scan and ranged AP, ``timestamp`` exactly the scan's, ``std_m`` empty where the
source gives none. The sidecar is found beside the recording (``walk1.rtt.csv``) or in an
``rtt/`` folder next to it (``rtt/walk1.rtt.csv``, as the datasets ship it).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TextIO

from ..config import normalize_mac
from ..errors import RecordingError
from ..scan import Range
from .base import Reader

RTT_HEADER = "timestamp,mac,distance_m,std_m"
RTT_SUFFIX = ".rtt.csv"
RTT_FOLDER = "rtt"
# A range beyond this is no measurement of a building (the datasets hold a few of kilometres:
# they are kept, as outliers the engine must survive, but not 1e300 or inf).
MAX_RANGE_M = 1e6
RttRow = tuple[float, Range]


def rtt_path(recording: str | Path) -> Path | None:
    """The sidecar of ``recording``: ``<rec>.rtt.csv`` beside it, else ``rtt/<rec>.rtt.csv``;
    None when neither exists (a recording without ranges)."""
    path = Path(recording)
    name = path.stem + RTT_SUFFIX
    for candidate in (path.with_name(name), path.parent / RTT_FOLDER / name):
        if candidate.is_file():
            return candidate
    return None


def sidecar_for(recording: str | Path) -> Path:
    """Where a writer puts the sidecar of a new recording: beside it."""
    path = Path(recording)
    return path.with_name(path.stem + RTT_SUFFIX)


class RttReader(Reader[RttRow]):
    """``(timestamp, Range)`` rows in file order; blank, ``#`` and header lines are skipped,
    anything else malformed is a ``RecordingError`` naming file and line."""

    def __iter__(self) -> Iterator[RttRow]:
        lines = self._lines()
        try:
            for number, line in lines:
                text = line.strip()
                if not text or text.startswith("#") or text.lower().startswith("timestamp"):
                    continue
                yield self._row(number, text)
        finally:
            lines.close()

    def _row(self, number: int, text: str) -> RttRow:
        fields = text.split(",")
        if len(fields) != 4:
            raise self._fail(number, "expected timestamp,mac,distance_m,std_m")
        mac = normalize_mac(fields[1].strip())
        if mac is None:
            raise self._fail(number, f"not a MAC address: {fields[1][:40]!r}")
        try:
            t, distance = float(fields[0]), float(fields[2])
            std = float(fields[3]) if fields[3].strip() else None
        except ValueError:
            raise self._fail(number, f"not a number in {text[:80]!r}") from None
        if not math.isfinite(t):
            raise self._fail(number, f"non-finite timestamp in {text[:80]!r}")
        if not (math.isfinite(distance) and abs(distance) <= MAX_RANGE_M):
            raise self._fail(number, f"distance_m not a range within ±{MAX_RANGE_M:g} m")
        if std is not None and not (math.isfinite(std) and 0 <= std <= MAX_RANGE_M):
            raise self._fail(number, f"std_m must be a finite spread >= 0, not {fields[3]!r}")
        return t, Range(mac, distance, std)

    def by_timestamp(self) -> dict[float, tuple[Range, ...]]:
        """The ranges of each scan, keyed by its exact timestamp."""
        grouped: dict[float, list[Range]] = defaultdict(list)
        for t, r in self:
            grouped[t].append(r)
        return {t: tuple(rs) for t, rs in grouped.items()}


class RttWriter:
    """Appends a scan's ranges to a sidecar, one flush per scan, so a killed writer leaves
    every completed scan's ranges readable."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        try:
            # held open across scans and closed in close(), like the recording writers
            self._file: TextIO | None = open(  # noqa: SIM115
                self.path, "w", encoding="ascii", newline="\n"
            )
        except OSError as e:
            raise RecordingError(f"{self.path}: cannot write ranges: {e.strerror or e}") from None
        self._file.write(RTT_HEADER + "\n")
        self._file.flush()

    def write(self, timestamp: float, ranges: Iterable[Range]) -> None:
        if self._file is None:
            raise RecordingError(f"{self.path}: ranges file already closed")
        for r in ranges:
            std = "" if r.std_m is None else f"{r.std_m:.3f}"
            self._file.write(f"{timestamp:.6f},{r.mac},{r.distance_m:.3f},{std}\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> RttWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
