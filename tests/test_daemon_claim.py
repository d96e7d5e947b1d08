"""One robot name, one daemon: a second daemon with the same name, connected to the first,
refuses to start (or, with --take-over, starts with a warning). Two real daemon subprocesses
on loopback, the second connecting to the first."""

from __future__ import annotations

import signal
import subprocess

from helpers.daemon import ROBOT, Daemon, Subscriber
from helpers.zenoh_peers import endpoint, free_port, wait_for


def second(tmp_path, first_port: int, *extra: str) -> Daemon:
    """A daemon listening on its own port and connected to the first one's."""
    (tmp_path / "second").mkdir(exist_ok=True)
    return Daemon(tmp_path / "second", free_port(), "--connect", endpoint(first_port), *extra)


def test_a_second_daemon_with_the_same_name_refuses_in_one_line(tmp_path) -> None:
    port = free_port()
    sub = Subscriber(port)
    first = Daemon(tmp_path, port).start()
    try:
        assert wait_for(lambda: len(sub.times()) >= 3, 30), first.output()
        out = tmp_path / "second.csv"
        dup = second(tmp_path, port, "-C", "8", "-o", str(out))
        done = subprocess.run(dup.args, capture_output=True, text=True, timeout=60)
        assert done.returncode == 5, done.stderr
        assert done.stderr.strip().splitlines() == [
            f"driverwom: robot {ROBOT!r} is taken: another daemon holds "
            f"driverwom/{ROBOT}/alive (stop it, choose another --robot, or start with "
            "--take-over)"
        ]
        assert not out.exists()  # refused before any output was opened
        assert first.proc.poll() is None  # the first one serves on, alone
        assert sub.status()["pid"] == first.proc.pid
    finally:
        code = first.stop(signal.SIGTERM)
        sub.close()
    assert code == 0, first.output()


def test_take_over_starts_anyway_with_a_warning(tmp_path) -> None:
    port = free_port()
    sub = Subscriber(port)
    first = Daemon(tmp_path, port).start()
    try:
        assert wait_for(lambda: len(sub.times()) >= 3, 30), first.output()
        taker = second(tmp_path, port, "--take-over").start()
        try:
            assert wait_for(lambda: "publishing" in taker.output(), 30), taker.output()
            assert "WARNING: another daemon already publishes as 'testbot'; taking over" in (
                taker.output()
            )
        finally:
            assert taker.stop(signal.SIGTERM) == 0, taker.output()
    finally:
        code = first.stop(signal.SIGTERM)
        sub.close()
    assert code == 0, first.output()
