"""Log lines on stderr, the same for every daemon: ``<prog>: <LEVEL>: <message>``.

journald adds the time and the unit name, so a line carries neither; the program name stays
because the same terminal often shows several of them (``make demo``, a shell running both).
"""

from __future__ import annotations

import logging
import sys

_OURS = "_driverwom_handler"  # marks the handler installed here, so a second call replaces it


def configure_logging(prog: str, *, verbose: bool = False, level: int = logging.INFO) -> None:
    """Send every logger's records (ours and the libraries') to stderr, prefixed with ``prog``.

    Set on the root logger so that the warnings of modules that log under their own name (the
    nl80211 radio) read like the daemon's own; ``level`` is the least that is shown (a daemon
    logs its INFO lines to the journal), ``verbose`` adds debug messages.
    """
    root = logging.getLogger()
    for handler in [h for h in root.handlers if getattr(h, _OURS, False)]:
        root.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{prog}: %(levelname)s: %(message)s"))
    setattr(handler, _OURS, True)
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose else level)
