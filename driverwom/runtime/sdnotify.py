"""systemd's sd_notify protocol, spoken directly (no libsystemd binding needed).

A service of ``Type=notify`` tells systemd it is up (``READY=1``), what it is doing
(``STATUS=...``), that it is still alive (``WATCHDOG=1``, at least every ``WATCHDOG_USEC``) and
that it is going down (``STOPPING=1``) by sending datagrams to the AF_UNIX socket named in
``$NOTIFY_SOCKET``. A leading ``@`` names a socket in the abstract namespace. Without the
variable (started by hand, in tests) every call is a cheap no-op, so the daemon code never
has to ask whether it runs under systemd.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


class Notifier:
    """One connection to systemd's notify socket, for the life of the service."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self.address = _socket_address(env.get("NOTIFY_SOCKET", ""))
        self.watchdog_s = _watchdog_seconds(env)
        self._sock: socket.socket | None = None
        if self.address is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def watchdog_interval(self) -> float | None:
        """How often to send WATCHDOG=1: half the timeout, as sd_watchdog_enabled(3) advises."""
        return self.watchdog_s / 2 if self.watchdog_s else None

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` (``"READY=1"``, ...) as one datagram; False if nobody listens.

        Failures are swallowed: losing a status line must never take the service down (a
        missed watchdog is systemd's business, and it will act on it).
        """
        if self._sock is None or self.address is None:
            return False
        try:
            self._sock.sendto("\n".join(fields).encode(), self.address)
        except OSError:
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _socket_address(value: str) -> str | bytes | None:
    if value.startswith("@"):
        return b"\0" + value[1:].encode()  # abstract namespace
    if value.startswith("/"):
        return value
    return None  # unset, or a transport we do not speak (vsock:)


def _watchdog_seconds(env: Mapping[str, str]) -> float | None:
    """WATCHDOG_USEC is ours only if WATCHDOG_PID is unset or our pid (sd_watchdog_enabled)."""
    pid = env.get("WATCHDOG_PID")
    if pid and pid != str(os.getpid()):
        return None
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    return usec / 1e6 if usec > 0 else None
