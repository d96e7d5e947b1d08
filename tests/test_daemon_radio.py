"""Radio trouble at run time: counted, retried, never fatal; outputs stay complete.

The radio is the real replay backend on a real recording (written by the real CSV writer from
simulated scans) with one row broken in the middle, so every pass through the file ends in a
RecordingError, the way a flaky device ends a scan stream.
"""

from __future__ import annotations

import signal
import socket
import subprocess

from helpers.daemon import Daemon, Subscriber
from helpers.recordings import replay_recording
from helpers.zenoh_peers import free_port, wait_for

from driverwom.io.csv import CsvReader

GOOD_ROWS = 8


def test_radio_errors_are_counted_and_retried_and_the_csv_output_stays_whole(tmp_path) -> None:
    bad = replay_recording(tmp_path, GOOD_ROWS + 4, broken_at=GOOD_ROWS)
    out = tmp_path / "out.csv"
    port = free_port()
    sub = Subscriber(port)
    daemon = Daemon(tmp_path, port, "-C", "8", "-o", str(out))
    daemon.args[daemon.args.index("sim")] = f"replay:{bad}"
    daemon.start()
    try:
        # three passes through the file: the radio was reopened after each failure
        assert wait_for(lambda: len(sub.positions) >= 3 * GOOD_ROWS, 60), daemon.output()
        status = sub.status()
        assert status["errors"] >= 2
        assert "radio" in status["last_error"] and "not a number" in status["last_error"]
        assert status["scans"] >= 3 * GOOD_ROWS
        assert daemon.proc.poll() is None  # still serving
    finally:
        code = daemon.stop(signal.SIGTERM)
        sub.close()
    assert code == 0, daemon.output()
    assert "radio: RecordingError" in daemon.output()  # logged for the journal
    written = list(CsvReader(out))
    assert len(written) >= 3 * GOOD_ROWS
    assert not CsvReader(out).truncated  # SIGTERM closed the file after a whole row


def test_watchdog_is_fed_only_while_scans_arrive(tmp_path) -> None:
    """A replay with a 5 s hole between two scans stands in for a wedged radio: the watchdog
    keep-alives stop during the hole (so systemd would restart us) and resume after it."""
    path = replay_recording(tmp_path, 6)
    lines = path.read_text().splitlines(keepends=True)
    data = [i for i, line in enumerate(lines) if line[:1].isdigit()]
    for i in data[3:]:  # move the last three scans 5 s later
        row = lines[i].split(",")
        row[0] = f"{float(row[0]) + 5.0:.6f}"
        lines[i] = ",".join(row)
    path.write_text("".join(lines))
    notify_path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as systemd:
        systemd.bind(notify_path)
        systemd.settimeout(20)
        daemon = Daemon(tmp_path, free_port())
        daemon.args[daemon.args.index("sim")] = f"replay:{path}"
        daemon.start({"NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "1000000"})
        messages: list[str] = []
        try:
            while not messages or not messages[-1].startswith("STOPPING=1"):
                messages.append(systemd.recv(4096).decode())  # the replay ends by itself
        finally:
            try:  # STOPPING=1 comes before the exit: a SIGTERM now would race it
                daemon.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                daemon.stop(signal.SIGTERM)
        assert daemon.proc.returncode == 0, daemon.output()
    kinds = [m.split("\n")[0] for m in messages]
    # pings every 0.5 s while scans come and up to 1 s (the timeout) after, then none until
    # the hole ends: about 3-5 in all, where pinging regardless would give 11 over the 5.6 s
    assert kinds[0] == "READY=1" and kinds[-1] == "STOPPING=1"
    assert 1 <= kinds.count("WATCHDOG=1") <= 7, kinds
