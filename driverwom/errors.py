"""Errors a user can act on, and the exit code of each.

Every failure a robot engineer can cause or fix (bad config, missing device, no permission)
is raised as a ``DriverWomError`` whose text is one complete line; the console scripts print
it as ``<prog>: <line>`` and exit with the class's code (``driverwom.runtime.run_command``), so
no traceback ever reaches the terminal for these. Errors defined elsewhere (``BusError`` in
``bus``, ``PayloadError``, ``HardwareError`` in ``jiwy.hardware``) take their code from the
same table, so two kinds of failure never share one.
"""

from enum import IntEnum


class ExitCode(IntEnum):
    """Every exit code a driverwom command can end with (the README's errors paragraph)."""

    OK = 0
    FAILURE = 1  # any other one-line failure (an OSError, no daemon answered, ...)
    USAGE = 2  # a bad command line: unknown option, value out of range, missing -c
    CONFIG = 2  # a bad site or jiwy config: like a bad command line, what the user gave
    RADIO = 3  # the radio cannot deliver scans
    RECORDING = 4  # a recording or ground-truth file cannot be read or written
    BUS = 5  # the Zenoh session cannot be opened or used
    PAYLOAD = 6  # a bus message that is not what its key promises
    HARDWARE = 7  # the JIWY I/O failed
    INTERRUPTED = 130  # a second Ctrl-C while stopping (128 + SIGINT, as shells report it)


class DriverWomError(Exception):
    """A failure explained in one line, fit to print as is."""

    exit_code: int = ExitCode.FAILURE


class ConfigError(DriverWomError):
    """A site config that cannot be used; the message names file, line and field."""

    exit_code = ExitCode.CONFIG

    def __init__(self, path: str, line: int | None, field: str, problem: str) -> None:
        self.path, self.line, self.field, self.problem = path, line, field, problem
        where = f"{path}:{line}" if line else path
        super().__init__(f"{where}: {field}: {problem}")


class RadioError(DriverWomError):
    """The radio cannot deliver scans (no such device, no nl80211, interface down, ...)."""

    exit_code = ExitCode.RADIO


class RecordingError(DriverWomError):
    """A recording (CSV or XML) that cannot be read; the message names file and line."""

    exit_code = ExitCode.RECORDING
