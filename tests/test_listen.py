"""``driverwom listen`` as a real subprocess against a real publisher session in this process."""

from __future__ import annotations

import io
import json
import math
import os
import pty
import select
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pytest
from helpers.daemon import ROBOT as DAEMON_ROBOT
from helpers.daemon import Daemon
from helpers.zenoh_peers import driverwom_cmd, endpoint, free_port, listener_overrides

from driverwom import bus, payloads
from driverwom.commands.listen import CLEAR, Printer, Table, event, summary
from driverwom.commands.listen import Arrival as ListenArrival
from driverwom.scan import Range, Reading, Scan

ROBOT = "r7"


@dataclass
class Est:
    timestamp: float
    fix: bool = True
    x: float = 3.0
    y: float = 4.0
    z: float = float("nan")
    cov: np.ndarray = field(default_factory=lambda: np.diag([0.04, 0.09]))
    method: str = "gauss-newton+kalman"
    aps: tuple[str, ...] = ("00:07:0E:15:A4:90",)
    zone: str | None = "Lab"


@contextmanager
def publishing(port: int) -> Iterator[threading.Event]:
    """A daemon-like peer on ``port``: liveliness token, then position + scan + one bad
    payload every 50 ms until the block ends."""
    stop = threading.Event()
    with bus.open_session(None, listener_overrides(port)) as session:
        token = session.liveliness().declare_token(bus.alive_key(ROBOT))
        position = bus.declare_json_publisher(session, bus.position_key(ROBOT))
        scan = bus.declare_json_publisher(session, bus.scan_key(ROBOT))
        room = bus.declare_json_publisher(session, bus.room_key(ROBOT))

        def loop() -> None:
            while not stop.wait(0.05):
                now = time.time()
                position.put(payloads.encode_position(ROBOT, Est(now)))
                scan.put(
                    payloads.encode_scan(
                        ROBOT, Scan(now, (Reading("00:07:0E:15:A4:90", -50.0, 2437000000),))
                    )
                )
                room.put(b"{broken")

        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        try:
            yield stop
        finally:
            stop.set()
            thread.join()
            token.undeclare()


def run_listen(port: int, *args: str, timeout: float = 60) -> list[dict]:
    done = subprocess.run(
        driverwom_cmd("listen", "--connect", endpoint(port), *args),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()]


def test_piped_output_is_one_json_object_per_line_with_every_kind() -> None:
    port = free_port()
    with publishing(port):
        lines = run_listen(port, "--robot", ROBOT, "-n", "30")
    assert len(lines) == 30
    kinds = {line["kind"] for line in lines}
    assert {"alive", "position", "scan", "room"} <= kinds
    alive = next(line for line in lines if line["kind"] == "alive")
    assert alive == {**alive, "key": bus.alive_key(ROBOT), "data": {"alive": True}}
    position = next(line for line in lines if line["kind"] == "position")
    assert position["data"]["x"] == 3.0 and position["data"]["z"] is None
    assert position["data"]["cov"] == [[0.04, 0.0], [0.0, 0.09]]
    bad = next(line for line in lines if line["kind"] == "room")
    assert "JSON is malformed" in bad["error"] and "data" not in bad  # reported, and listen went on


def test_key_filter_and_no_alive() -> None:
    port = free_port()
    with publishing(port):
        lines = run_listen(port, "--key", "driverwom/*/position", "--no-alive", "-n", "5")
    assert {line["key"] for line in lines} == {bus.position_key(ROBOT)}


def test_a_ranging_daemons_scans_reach_listen_with_their_ranges(tmp_path) -> None:
    """A real daemon on the simulated radio ranging every AP: its scans carry the ranges over
    Zenoh, and listen's JSON lines show them, as decoded and validated."""
    port = free_port()
    daemon = Daemon(tmp_path, port, "-w", "sim:hallway,ftm=all,ftm_rate=1").start()
    try:
        key = bus.scan_key(DAEMON_ROBOT)
        lines = run_listen(port, "--key", key, "--no-alive", "-n", "10")
    finally:
        daemon.stop()
    assert len(lines) == 10 and all("data" in line for line in lines), lines
    ranges = [r for line in lines for r in line["data"].get("ranges", [])]
    assert len(ranges) >= 10, daemon.output()
    assert all(r["attempts"] == 8 and 0 < r["std_m"] < 1 for r in ranges)


def test_listen_started_first_picks_up_the_daemon_when_it_comes() -> None:
    port = free_port()
    proc = subprocess.Popen(
        driverwom_cmd("listen", "--connect", endpoint(port), "-n", "3", "--no-alive"),
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.5)  # nobody listens on the port yet: listen keeps retrying
    assert proc.poll() is None
    with publishing(port):
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert len(out.splitlines()) == 3


def test_sigterm_ends_listen_cleanly() -> None:
    port = free_port()
    with publishing(port):
        proc = subprocess.Popen(
            driverwom_cmd("listen", "--connect", endpoint(port)), stdout=subprocess.PIPE, text=True
        )
        first = proc.stdout.readline()  # it is up and printing
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=20)
    assert json.loads(first)["key"].startswith(f"driverwom/{ROBOT}/")
    assert proc.returncode == 0
    assert all(json.loads(line) for line in rest.splitlines())  # no half line at the end


def test_table_is_forced_with_table_even_when_piped() -> None:
    port = free_port()
    with publishing(port):
        proc = subprocess.Popen(
            driverwom_cmd("listen", "--connect", endpoint(port), "--table"),
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0
    last = out.split(CLEAR)[-1]
    assert bus.position_key(ROBOT) in last and "x=3.00 y=4.00" in last and "zone=Lab" in last


def test_table_rows_summarise_each_kind() -> None:
    now = time.time()

    def line(key: str, payload: bytes, kind: str = "sample", alive: bool = True) -> dict:
        return event(ListenArrival(key, kind, payload, now, alive))

    table = Table()
    table.add(line(bus.position_key("a"), payloads.encode_position("a", Est(now))))
    table.add(line(bus.position_key("c"), payloads.encode_position("c", Est(now, z=1.25))))
    table.add(line(bus.position_key("b"), payloads.encode_position("b", Est(now, fix=False))))
    table.add(line(bus.room_key("a"), payloads.encode_room("a", now, "Lab", "Hallway")))
    table.add(line(bus.alive_key("a"), b"", kind="alive", alive=False))
    text = table.render(now + 1.0)
    assert "x=3.00 y=4.00 m ±0.20/0.30" in text  # z unknown (2-D): not shown
    assert "x=3.00 y=4.00 z=1.25 m" in text
    assert "no fix (gauss-newton+kalman, 1 APs)" in text
    assert "Hallway -> Lab" in text
    assert "GONE" in text
    assert summary({"kind": "room", "error": "room: not JSON"}).startswith("!")
    assert text.splitlines()[2].startswith(bus.alive_key("a"))  # rows sorted by key


def test_scans_with_ranges_show_them_in_json_and_on_a_line_of_their_own() -> None:
    now = time.time()
    scan = Scan(
        now,
        (Reading("00:07:0E:15:A4:90", -50.0, 2437000000),),
        (
            Range("00:07:0E:15:A4:90", 7.836, 0.072, attempts=8, successes=7),
            Range("02:00:00:00:00:0B", 3.5),
        ),
    )
    line = event(ListenArrival(bus.scan_key("a"), "sample", payloads.encode_scan("a", scan), now))
    assert [r["distance_m"] for r in line["data"]["ranges"]] == [7.836, 3.5]
    assert line["data"]["ranges"][0]["successes"] == 7
    table = Table()
    table.add(line)
    rows = table.render(now).splitlines()
    assert rows[2].startswith(bus.scan_key("a")) and rows[2].endswith("1 APs A4:90:-50")
    assert rows[3].strip() == "2 ranges A4:90 7.84±0.07 m  00:0B 3.50 m"
    plain = payloads.encode_scan("a", Scan(now, scan.readings))
    table.add(event(ListenArrival(bus.scan_key("a"), "sample", plain, now)))
    assert len(table.render(now).splitlines()) == 3  # no ranges, no ranges line


def strict_json(text: str) -> dict:
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_output_is_valid_json_whatever_arrives() -> None:
    """Non-finite numbers sent by anyone become an error line or null, never a bare NaN."""
    out = io.StringIO()
    printer = Printer(out, table=False)
    now = time.time()
    for key, payload in [
        (bus.position_key("a"), b'{"v":1,"robot":"a","t":1e400}'),
        (bus.position_key("a"), b'{"v":1,"robot":"a","t":NaN}'),
        ("elsewhere/x", b'{"deep":' + b"[" * 100_000 + b"]" * 100_000 + b"}"),
        ("elsewhere/x", b'{"n":' + b"9" * 400 + b"}"),
        (bus.room_key("a"), b"\xff\xfe"),
    ]:
        printer.show(event(ListenArrival(key, "sample", payload, now)))
    printer.show({"key": "k", "kind": "x", "received": math.nan, "data": {"x": math.inf}})
    lines = [strict_json(text) for text in out.getvalue().splitlines()]
    assert [("error" in line) for line in lines] == [True, True, True, False, True, False]
    assert lines[3]["data"]["n"] == int("9" * 400)
    assert lines[5]["received"] is None and lines[5]["data"]["x"] is None


def test_a_daemon_going_away_is_an_alive_false_line() -> None:
    port = free_port()
    proc = subprocess.Popen(
        driverwom_cmd("listen", "--connect", endpoint(port), "--key", bus.alive_key(ROBOT)),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        with publishing(port):
            came = json.loads(proc.stdout.readline())
        went = json.loads(proc.stdout.readline())  # the token was undeclared on the way out
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)
    assert (came["kind"], came["data"]) == ("alive", {"alive": True})
    assert (went["kind"], went["data"]) == ("alive", {"alive": False})


def test_on_a_terminal_the_default_is_the_live_table() -> None:
    port = free_port()
    controller, terminal = pty.openpty()
    with publishing(port):
        proc = subprocess.Popen(
            driverwom_cmd("listen", "--connect", endpoint(port)),
            stdout=terminal,
            stderr=subprocess.DEVNULL,
        )
        os.close(terminal)
        seen = b""
        deadline = time.monotonic() + 30

        def last_screen() -> bytes:
            return seen.split(CLEAR.encode())[-1]

        while b"x=3.00 y=4.00 m" not in last_screen() and time.monotonic() < deadline:
            ready, _, _ = select.select([controller], [], [], 1.0)
            if ready:
                seen += os.read(controller, 65536)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    os.close(controller)
    screen = seen.split(CLEAR.encode())[-1].decode()
    assert CLEAR.encode() in seen and "{" not in screen.split("\n")[0]  # a table, not JSON
    assert bus.position_key(ROBOT) in screen and "x=3.00 y=4.00 m" in screen


def test_status_prints_each_daemons_reply_and_fails_in_one_line_when_none_answers(
    tmp_path,
) -> None:
    port = free_port()
    daemon = Daemon(tmp_path, port).start()
    try:
        replies: list[dict] = []
        for _ in range(20):  # the daemon may still be starting: --status waits only 3 s
            done = subprocess.run(
                driverwom_cmd("listen", "--connect", endpoint(port), "--status"),
                capture_output=True,
                text=True,
                timeout=60,
            )
            if done.returncode == 0:
                replies = [json.loads(line) for line in done.stdout.splitlines()]
                break
    finally:
        daemon.stop(signal.SIGTERM)
    assert len(replies) == 1, daemon.output()
    assert replies[0]["key"] == bus.status_key(DAEMON_ROBOT) and replies[0]["kind"] == "status"
    assert replies[0]["data"]["robot"] == DAEMON_ROBOT and replies[0]["data"]["scans"] >= 0

    nobody = subprocess.run(
        driverwom_cmd("listen", "--connect", endpoint(free_port()), "--status"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert nobody.returncode == 1
    assert nobody.stderr.strip().splitlines() == [
        "driverwom: no daemon answered on driverwom/*/status within 3 s (running? reachable?)"
    ]


@pytest.mark.parametrize("name", ["*", "**", "r$*", "r1/position", ""])
def test_a_wildcard_robot_name_is_refused_every_robot_is_the_default(name: str) -> None:
    for extra in ((), ("--status",)):
        done = subprocess.run(
            driverwom_cmd("listen", "--robot", name, "--connect", endpoint(free_port()), *extra),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip().splitlines() == [
            f"driverwom: robot name {name!r}: use 1 to {bus.ROBOT_MAX_LEN} letters, digits, "
            "'_', '-', '.'; leave out --robot for every robot"
        ]
