"""Wi-Fi RTT sidecars, ``<rec>.rtt.csv``: the FTM ranges measured beside a recording's scans.

Listings B.1 and B.2 have no room for ranges, and the 2008 readers must keep reading our
recordings, so ranges live in a file of their own (the shared datasets' format)::

    timestamp,mac,distance_m,std_m
    1664550000.000000,02:00:5E:00:00:01,7.836,0.072

one row per scan and ranged AP, ``timestamp`` exactly the scan's, ``std_m`` empty where the
source gives none. The sidecar is found beside the recording (``walk1.rtt.csv``) or in an
``rtt/`` folder next to it (``rtt/walk1.rtt.csv``, as the datasets ship it).

``RttSidecar`` is the recording channels' companion: the CSV and XML outputs get one, which
writes ``<out>.rtt.csv`` beside them once the first range arrives.
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
from collections import defaultdict
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TextIO

from ..config import normalize_mac
from ..errors import DriverWomError
from ..scan import MAX_RANGE_M, Range, Scan
from . import values
from .base import Listener, Reader, display_name, write_error

RTT_HEADER = "timestamp,mac,distance_m,std_m"
RTT_SUFFIX = ".rtt.csv"
RTT_FOLDER = "rtt"
RttRow = tuple[float, Range]

__all__ = [
    "MAX_RANGE_M",
    "RttReader",
    "RttSidecar",
    "RttWriter",
    "rtt_path",
    "sidecar_for",
    "write_rtt_csv",
]


def rtt_path(recording: str | Path) -> Path | None:
    """The sidecar of ``recording``: ``<rec>.rtt.csv`` beside it, else ``rtt/<rec>.rtt.csv``;
    None when neither exists (a recording without ranges). Anything there but a directory
    counts (a FIFO, a link to a device): it is read and refused by the reader in one line
    rather than silently ignored."""
    path = Path(recording)
    name = path.stem + RTT_SUFFIX
    for candidate in (path.with_name(name), path.parent / RTT_FOLDER / name):
        if candidate.exists() and not candidate.is_dir():
            return candidate
    return None


def sidecar_for(recording: str | Path) -> Path:
    """Where a writer puts the sidecar of a new recording: beside it."""
    path = Path(recording)
    return path.with_name(path.stem + RTT_SUFFIX)


class RttReader(Reader[RttRow]):
    """``(timestamp, Range)`` rows in file order; blank, ``#`` and header lines are skipped,
    anything else malformed is a ``RecordingError`` naming file and line. A last line without
    its newline is what a killed writer leaves (rows are written whole, newline included):
    it is skipped and ``truncated`` set, since a cut-off ``0.072`` would read as ``0.0``."""

    def __iter__(self) -> Iterator[RttRow]:
        self.truncated = False
        lines = self._lines()
        try:
            for number, line in lines:
                if not line.endswith("\n"):
                    self.truncated = bool(line.strip())
                    break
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
            t = values.timestamp(fields[0])
        except ValueError as err:
            raise self._fail(number, str(err)[:120]) from None
        try:
            distance = float(fields[2])
            std = float(fields[3]) if fields[3].strip() else None
        except ValueError:
            raise self._fail(number, f"not a number in {text[:80]!r}") from None
        if not (math.isfinite(distance) and abs(distance) <= MAX_RANGE_M):
            raise self._fail(number, f"distance_m not a range within ±{MAX_RANGE_M:g} m")
        if std is not None and not (math.isfinite(std) and 0 <= std <= MAX_RANGE_M):
            raise self._fail(number, f"std_m must be a finite spread >= 0, not {fields[3][:40]!r}")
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
        except OSError as err:
            raise write_error(self.path, "ranges", err) from None
        self._write(RTT_HEADER + "\n")

    def _write(self, text: str) -> None:
        if self._file is None:
            raise DriverWomError(f"ranges file {display_name(self.path)} is closed")
        try:
            self._file.write(text)
            self._file.flush()
        except OSError as err:
            file, self._file = self._file, None
            with contextlib.suppress(OSError):
                file.close()  # what reached the disk stays; nothing more is written
            raise write_error(self.path, "ranges", err) from None

    def write(self, timestamp: float, ranges: Iterable[Range]) -> None:
        """One scan's rows, flushed together; a distance or spread the format cannot hold
        (not finite, beyond ``MAX_RANGE_M``; a timestamp the reader refuses) is left out rather
        than written unreadable."""
        if not (math.isfinite(timestamp) and abs(timestamp) <= values.TIMESTAMP_LIMIT_S):
            return
        rows = []
        for r in ranges:
            if not (math.isfinite(r.distance_m) and abs(r.distance_m) <= MAX_RANGE_M):
                continue
            ok_std = r.std_m is not None and math.isfinite(r.std_m) and 0 <= r.std_m <= MAX_RANGE_M
            std = f"{r.std_m:.3f}" if ok_std else ""
            rows.append(f"{timestamp:.6f},{r.mac},{r.distance_m:.3f},{std}\n")
        self._write("".join(rows))

    def close(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            try:
                file.close()
            except OSError as err:
                raise write_error(self.path, "ranges", err) from None

    def __enter__(self) -> RttWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_rtt_csv(path: str | Path, scans: Iterable[Scan]) -> bool:
    """Write the ranges of ``scans`` (say ``simulate(...).scans``) as a sidecar; none is
    written, and False returned, when no scan has ranges (the writers' rule)."""
    writer: RttWriter | None = None
    try:
        for scan in scans:
            if scan.ranges:
                writer = writer or RttWriter(path)
                writer.write(scan.timestamp, scan.ranges)
    finally:
        if writer is not None:
            writer.close()
    return writer is not None


class RttSidecar(Listener):
    """The ranges of a recording being written, in ``sidecar_for(recording)``.

    Created only once a scan brings ranges, so a radio that cannot range leaves no empty
    sidecar beside every recording (and no ranging capability has to be known up front). A
    sidecar already there belonged to the recording this one overwrites: it is removed at
    start, or its ranges would be replayed with the new scans. A recording that is not a
    regular file (``-o /dev/null``, a FIFO) gets no sidecar.
    """

    def __init__(self, recording: str | Path) -> None:
        self.path = str(sidecar_for(recording))
        self._writer: RttWriter | None = None
        self.enabled = _is_regular(recording)
        if not self.enabled:
            return
        try:
            mode = os.lstat(self.path).st_mode
        except FileNotFoundError:
            return
        except OSError as err:
            raise write_error(self.path, "ranges", err) from None
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            raise DriverWomError(
                f"cannot write ranges file {display_name(self.path)}: not a regular file"
            )
        try:
            os.unlink(self.path)
        except OSError as err:
            raise write_error(self.path, "ranges", err) from None

    def on_scan(self, scan: Scan) -> None:
        if not scan.ranges or not self.enabled:
            return
        if self._writer is None:
            self._writer = RttWriter(self.path)
        self._writer.write(scan.timestamp, scan.ranges)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _is_regular(path: str | Path) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except (OSError, ValueError):
        return False
