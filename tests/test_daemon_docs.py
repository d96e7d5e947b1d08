"""docs/daemon.md's example subscriber, run as written (only its endpoint moved to a free port)
against a real daemon: what the README promises, a user can paste."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from helpers.daemon import ROBOT, Daemon, Subscriber
from helpers.zenoh_peers import endpoint, free_port

from driverwom import bus

DOC = Path(__file__).resolve().parent.parent / "docs" / "daemon.md"


def example(name: str) -> str:
    found = re.search(rf"<!-- example: {name} -->\n```python\n(.*?)```", DOC.read_text(), re.S)
    assert found, f"no example {name!r} in {DOC}"
    return found.group(1)


def test_example_subscriber_prints_status_then_positions_and_stops_on_ctrl_c(tmp_path) -> None:
    code = example("subscriber")
    assert bus.DEFAULT_LISTEN in code
    port = free_port()
    daemon = Daemon(tmp_path, port).start()
    probe = Subscriber(port)
    proc = None
    try:
        probe.status()  # the daemon is up and its queryable known
        script = tmp_path / "subscriber.py"
        script.write_text(code.replace(bus.DEFAULT_LISTEN, endpoint(port)))
        proc = subprocess.Popen(
            [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        lines = [proc.stdout.readline() for _ in range(6)]
        proc.send_signal(signal.SIGINT)
        interrupted = time.monotonic()
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            raise AssertionError(f"Ctrl-C did not stop it in 60 s; stderr: {err[-2000:]}") from None
        print(f"Ctrl-C to exit: {time.monotonic() - interrupted:.2f} s")
    finally:
        if proc is not None and proc.poll() is None:  # it ignored Ctrl-C: fail, but leak nothing
            proc.kill()
            proc.wait()
        probe.close()
        daemon.stop(signal.SIGTERM)
    assert re.fullmatch(rf"{ROBOT}: \d+\.\d+ Hz, 0 errors\n", lines[0]), lines
    for line in lines[1:]:
        assert re.fullmatch(rf"{ROBOT}: x=-?\d+\.\d\d y=-?\d+\.\d\d m zone=\w+\n", line), lines
    assert proc.returncode == 0, err
