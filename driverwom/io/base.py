"""Where scans go: every output channel is a ``Listener`` (python-can style).

One scan feeds every selected listener in turn; a listener must not block the scan loop
(UDP is sendto on a non-blocking socket; files are written and flushed per scan).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..scan import Scan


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
