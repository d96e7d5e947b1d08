"""An input that can never work is retried with back-off, then given up: a one-line reason,
the input's exit code, and no watchdog keep-alive while it fails, so systemd sees a daemon
that cannot work (restart limit) instead of one that looks busy.

The input is the real replay radio on a recording whose first row is broken, so every pass
ends in a RecordingError before any scan; systemd is a datagram socket in this process.
"""

from __future__ import annotations

import re
import socket
import time

from helpers.daemon import Daemon
from helpers.recordings import replay_recording
from helpers.zenoh_peers import free_port

from driverwom.daemon.health import FailingInput
from driverwom.errors import ExitCode

GIVE_UP_S = 2.0


def test_a_corrupt_recording_is_retried_then_given_up_without_feeding_the_watchdog(
    tmp_path,
) -> None:
    bad = replay_recording(tmp_path, 6, broken_at=0)
    notify_path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as systemd:
        systemd.bind(notify_path)
        systemd.settimeout(30)
        daemon = Daemon(tmp_path, free_port(), "--give-up-after", str(GIVE_UP_S))
        daemon.args[daemon.args.index("sim")] = f"replay:{bad}"
        daemon.start({"NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "400000"})
        messages: list[str] = []
        ready = stopping = 0.0  # the span the daemon itself reports, not its start-up
        while not messages or not messages[-1].startswith("STOPPING=1"):
            messages.append(systemd.recv(4096).decode())
            if messages[-1].startswith("READY=1"):
                ready = time.monotonic()
        stopping = time.monotonic()
        code = daemon.proc.wait(timeout=30)
    assert code == ExitCode.RECORDING, daemon.output()
    # it gives up after the bounded time, not at once and not much later (the first failure
    # comes right after READY; a loaded machine may add seconds, never tens of them)
    assert GIVE_UP_S / 2 <= stopping - ready < GIVE_UP_S + 10
    kinds = [m.split("\n")[0] for m in messages]
    assert kinds[0] == "READY=1" and kinds[-1] == "STOPPING=1", kinds
    assert "WATCHDOG=1" not in kinds  # pinged every 0.2 s if retries counted as progress

    lines = daemon.output().strip().splitlines()
    assert "Traceback" not in daemon.output()
    retries = [line for line in lines if "radio: RecordingError" in line and "retrying" in line]
    assert len(retries) >= 2  # 0.5 s, then 1 s, ... within the 2 s
    assert all(re.search(r"; retrying in \d+(\.\d+)? s$", line) for line in retries)
    assert re.fullmatch(
        r"driverwom: giving up: the input failed for \d+ s \(--give-up-after 2; \d+ failures, "
        r"last: RecordingError: .*walk\.csv:\d+: timestamp .* is not a number\)",
        lines[-1],
    ), lines[-1]


def test_a_recording_that_plays_between_its_errors_keeps_working() -> None:
    """The judgement the daemon applies per tick, on a made-up timeline: errors only, then
    scans with an error now and then, then quiet back-off ticks."""
    clock = FailingInput()
    assert clock.update(scans=0, failures=1, now=0.0) == 0.0  # failing from now on
    assert clock.update(scans=0, failures=1, now=1.0) == 1.0  # a quiet tick: still failing
    assert clock.update(scans=0, failures=2, now=2.0) == 2.0
    assert clock.update(scans=5, failures=2, now=2.5) == 0.0  # scans and no error: working
    assert clock.update(scans=8, failures=3, now=3.0) == 0.0  # fails again: the clock restarts
    assert clock.update(scans=8, failures=3, now=4.0) == 1.0
    # a radio that refuses every trigger: empty rows keep coming, each with an error
    assert clock.update(scans=20, failures=9, now=5.0) == 2.0
