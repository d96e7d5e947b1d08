"""RTT sidecars: the shared datasets' format read as it is, written per scan, found beside a
recording or in its rtt/ folder, and attached to the replayed scans by timestamp."""

from __future__ import annotations

from pathlib import Path

import pytest

from driverwom.errors import RecordingError
from driverwom.io import read_scans
from driverwom.io.rtt import RttReader, RttWriter, rtt_path, sidecar_for
from driverwom.scan import Range


def test_shared_sidecars_attach_to_their_scans(datasets: Path) -> None:
    rec = datasets / "conference-room" / "walk1_13.csv"
    sidecar = rtt_path(rec)
    assert sidecar == datasets / "conference-room" / "rtt" / "walk1_13.rtt.csv"
    rows = list(RttReader(sidecar))
    ranged = [s for s in read_scans(rec) if s.ranges]
    assert sum(len(s.ranges) for s in ranged) == len(rows)
    stamps = {t for t, _ in rows}
    assert {s.timestamp for s in ranged} == stamps


def test_static_site_sidecar_has_no_std(datasets: Path) -> None:
    rows = list(RttReader(datasets / "office-static" / "rtt" / "point_0_0.rtt.csv"))
    assert rows and all(r.std_m is None for _, r in rows)


def test_writer_round_trip_and_beside_lookup(tmp_path: Path) -> None:
    rec = tmp_path / "run.csv"
    rec.write_text("")
    assert rtt_path(rec) is None
    with RttWriter(sidecar_for(rec)) as w:
        w.write(10.5, [Range("02:00:5E:00:00:01", 7.25, 0.1), Range("02:00:5E:00:00:02", 3.0)])
        w.write(10.6, [])
    assert rtt_path(rec) == tmp_path / "run.rtt.csv"
    rows = list(RttReader(tmp_path / "run.rtt.csv"))
    assert rows == [
        (10.5, Range("02:00:5E:00:00:01", 7.25, 0.1)),
        (10.5, Range("02:00:5E:00:00:02", 3.0, None)),
    ]


@pytest.mark.parametrize(
    "line",
    [
        "1,02:00:5E:00:00:01,nan,",
        "1,02:00:5E:00:00:01,1e400,",
        "inf,02:00:5E:00:00:01,1,",
        "1,not-a-mac,1,",
        "1,02:00:5E:00:00:01,1,-1",
        "1,02:00:5E:00:00:01,1",
    ],
)
def test_bad_rows_name_file_and_line(tmp_path: Path, line: str) -> None:
    path = tmp_path / "x.rtt.csv"
    path.write_text("timestamp,mac,distance_m,std_m\n" + line + "\n")
    with pytest.raises(RecordingError, match=r"x\.rtt\.csv:2:"):
        list(RttReader(path))
