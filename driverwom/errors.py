"""Errors a user can act on.

Every failure a robot engineer can cause or fix (bad config, missing device, no permission)
is raised as a ``DriverWomError`` whose text is one complete line; the CLI prints it and exits
non-zero, so no traceback ever reaches the terminal for these.
"""


class DriverWomError(Exception):
    """A failure explained in one line, fit to print as is."""

    exit_code = 1


class ConfigError(DriverWomError):
    """A site config that cannot be used; the message names file, line and field."""

    exit_code = 2

    def __init__(self, path: str, line: int | None, field: str, problem: str) -> None:
        self.path, self.line, self.field, self.problem = path, line, field, problem
        where = f"{path}:{line}" if line else path
        super().__init__(f"{where}: {field}: {problem}")


class RadioError(DriverWomError):
    """The radio cannot deliver scans (no such device, no nl80211, interface down, ...)."""

    exit_code = 3


class RecordingError(DriverWomError):
    """A recording (CSV or XML) that cannot be read; the message names file and line."""

    exit_code = 4
