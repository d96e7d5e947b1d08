"""Output channels (writers, one ``Listener`` each) and the recording readers.

``open_writers(mask, config, ...)`` builds the writers of a ``-C`` mask; ``read_scans(path)``
replays a CSV, XML or MCAP recording, whichever the file holds; ``TruthReader`` / ``TruthWriter``
read and write the ground truth beside a recording.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import RecordingError
from ..scan import Scan
from .base import Listener, Reader, open_input
from .channels import CSV, SCREEN, UDP, XML, open_writers, output_paths
from .csv import CsvReader, CsvWriter
from .rtt import RttReader, RttWriter, rtt_path
from .screen import ScreenWriter
from .truth import TruthReader, TruthWriter, truth_path, write_truth_csv
from .udp import DatagramError, UdpWriter, decode_datagram
from .xml import XmlReader, XmlWriter

if TYPE_CHECKING:
    from .mcap import McapScanReader

__all__ = [
    "CSV",
    "SCREEN",
    "UDP",
    "XML",
    "CsvReader",
    "CsvWriter",
    "DatagramError",
    "Listener",
    "Reader",
    "RttReader",
    "RttWriter",
    "ScreenWriter",
    "TruthReader",
    "TruthWriter",
    "UdpWriter",
    "XmlReader",
    "XmlWriter",
    "decode_datagram",
    "open_recording",
    "open_writers",
    "output_paths",
    "read_scans",
    "rtt_path",
    "truth_path",
    "write_truth_csv",
]


def open_recording(path: str | Path) -> CsvReader | XmlReader | McapScanReader:
    """The reader for a recording, chosen by content (MCAP's magic bytes, else first
    non-blank character ``<`` = XML, else CSV), since a recording's name need not say what
    it holds."""
    with open_input(path, binary=True) as source:
        raw = source.read(4096)
    head = raw.lstrip(b"\xef\xbb\xbf \t\r\n")
    if not head:
        raise RecordingError(f"{path}: empty recording")
    from .mcap import MAGIC, McapScanReader  # the mcap library, only when replaying

    if raw.startswith(MAGIC):
        return McapScanReader(path)
    return XmlReader(path) if head.startswith(b"<") else CsvReader(path)


def read_scans(path: str | Path) -> Iterator[Scan]:
    """The recording's scans, each with the ranges its RTT sidecar holds for its timestamp
    (``io.rtt``; a recording without a sidecar has no ranges)."""
    scans = iter(open_recording(path))
    sidecar = rtt_path(path)
    if sidecar is None:
        return scans
    ranges = RttReader(sidecar).by_timestamp()
    return (replace(s, ranges=ranges.get(s.timestamp, s.ranges)) for s in scans)
