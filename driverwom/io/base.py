"""What every file format shares: writers are ``Listener``s, readers are ``Reader``s.

Writers (python-can style): one scan feeds every selected listener in turn; a listener must
not block the scan loop (UDP is sendto on a non-blocking socket; files are written and flushed
per scan). Readers are iterables of records that can be iterated again; every problem is a
``RecordingError`` naming file and line, and ``truncated`` tells that the last record was cut
off by a killed writer and skipped.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Generic, Literal, TypeVar, overload

from ..errors import DriverWomError, RecordingError
from ..scan import Scan

T = TypeVar("T")


class Listener(ABC):
    @abstractmethod
    def on_scan(self, scan: Scan) -> None:
        """Take one scan; called from the scan loop."""

    def close(self) -> None:
        """Finish the output (close files, end the XML document); safe to call twice."""

    def __enter__(self) -> Listener:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Reader(ABC, Generic[T]):
    """A file of records (scans, truth rows), read afresh by every iteration."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        self.truncated = False

    @abstractmethod
    def __iter__(self) -> Iterator[T]:
        """The records in file order; sets ``truncated`` when the file ends mid-record."""

    def _fail(self, line: int | None, problem: str) -> RecordingError:
        where = f"{self.path}:{line}" if line else self.path
        return RecordingError(f"{where}: {problem}")


def open_output(path: str | Path, what: str) -> IO[bytes]:
    """Open a recording for writing, or fail with one line the user can act on."""
    try:
        return open(path, "wb")
    except OSError as err:
        raise DriverWomError(f"cannot write {what} file {path}: {err.strerror}") from err


@overload
def open_input(path: str | Path, binary: Literal[False] = False) -> IO[str]: ...
@overload
def open_input(path: str | Path, binary: Literal[True]) -> IO[bytes]: ...
def open_input(path: str | Path, binary: bool = False) -> IO[Any]:
    """Open a recording for reading; a BOM is skipped (spreadsheet exports) and undecodable
    bytes become U+FFFD rather than a traceback."""
    try:
        if binary:
            return open(path, "rb")
        return open(path, encoding="utf-8-sig", errors="replace")
    except OSError as err:
        raise RecordingError(f"cannot read recording {path}: {err.strerror}") from err
