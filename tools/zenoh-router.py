#!/usr/bin/env python3
"""A Zenoh router for hosts without zenohd: one Python session in router mode.

zenohd is the production router; it is not on PyPI, so this stands in for it where only the
Python package is installed (tests, a lab). It routes exactly as zenohd does (same Rust core,
same TLS and access_control), without zenohd's plugins (REST, storages).

    tools/zenoh-router.py CONFIG.json5

Prints ``ready`` on stdout once it listens, runs until SIGTERM or SIGINT. A config that does
not load or a port that is taken is one line on stderr and exit code 2 or 5.
"""

from __future__ import annotations

import sys
import threading

from driverwom import bus
from driverwom.errors import DriverWomError
from driverwom.runtime import stop_on_signals


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: zenoh-router.py CONFIG.json5", file=sys.stderr)
        return 2
    stop = threading.Event()
    try:
        config = bus.load_zenoh_config(argv[0])
        with stop_on_signals(stop), bus.open_session_from(config, argv[0]):
            print("ready", flush=True)
            stop.wait()
    except DriverWomError as exc:
        print(f"zenoh-router: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
