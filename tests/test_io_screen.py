"""Screen channel: plain lines when piped, a rate-limited table on a real pseudo-terminal."""

from __future__ import annotations

import io
import os
from pathlib import Path

import pytest

from driverwom.config import load_config
from driverwom.io.screen import CLEAR_SCREEN, HOME, ScreenWriter, bar
from driverwom.scan import Range, Reading, Scan

ROOT = Path(__file__).resolve().parents[1]
CONFIG = load_config(ROOT / "etc/driverwom/floor8.xml")
A4_90, A0_00, LAB = CONFIG.macs()


class FakeClock:
    """Scan loop time under test control: lets the test count refreshes, not measure them."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_piped_output_is_one_plain_line_per_scan() -> None:
    out = io.StringIO()
    writer = ScreenWriter(CONFIG, out)
    assert not writer.tty
    for i in range(50):  # far faster than 10 Hz: piped lines are data, none is skipped
        writer.on_scan(Scan(100.0 + i, (Reading(A0_00, -27, 2462000000),)))
    lines = out.getvalue().splitlines()
    assert len(lines) == 50
    assert lines[0] == "100.000000  AP-8242 -  AP-8252 -27  AP-Lab -"
    assert "\x1b" not in out.getvalue()


def test_terminal_table_is_redrawn_at_most_ten_times_a_second() -> None:
    master, slave = os.openpty()
    os.set_blocking(master, False)
    chunks: list[bytes] = []

    def drain() -> None:  # keep the pty buffer from filling up and blocking the writer
        try:
            while chunk := os.read(master, 1 << 16):
                chunks.append(chunk)
        except BlockingIOError:
            pass

    clock = FakeClock()
    with os.fdopen(slave, "w") as terminal:
        writer = ScreenWriter(CONFIG, terminal, clock=clock)
        assert writer.tty
        for i in range(200):  # 2 s of scans at 100 Hz
            clock.now = i / 100
            writer.on_scan(Scan(1000.0 + i / 100, (Reading(A4_90, -54, 2437000000, age_s=0.05),)))
            drain()
        assert writer.count == 200
        assert 19 <= writer.draws <= 21
        assert writer.rate_hz == pytest.approx(100.0)
        screen = writer.table(1002.0)
        drain()  # before the slave closes: reading a pty without a slave is EIO
    os.close(master)
    output = b"".join(chunks).decode()
    assert output.startswith(CLEAR_SCREEN + HOME)
    assert output.count(HOME) == writer.draws
    rows = screen.split("\n")
    assert "scans 200" in rows[0] and "rate 100.0 Hz" in rows[0]
    assert rows[3].split() == ["AP-8242", A4_90, "-54", "2437", "0.1", bar(-54) + "\x1b[K"]
    assert rows[4].split()[:3] == ["AP-8252", A0_00, "-"]  # never heard


def test_strength_bar_spans_minus_100_to_minus_30_dbm() -> None:
    assert bar(-100) == "." * 20
    assert bar(-120) == "." * 20
    assert bar(-30) == "#" * 20
    assert bar(-65) == "#" * 10 + "." * 10


class ClosedPipe(io.StringIO):
    def write(self, text: str) -> int:
        raise BrokenPipeError


def test_reader_gone_silences_the_screen_without_stopping_the_scan() -> None:
    writer = ScreenWriter(CONFIG, ClosedPipe())
    for i in range(3):
        writer.on_scan(Scan(float(i), ()))
    assert (writer.broken, writer.count, writer.draws) == (True, 3, 0)


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_ranges_show_beside_the_rssi_once_a_radio_ranges() -> None:
    out = io.StringIO()
    writer = ScreenWriter(CONFIG, out)
    reading = Reading(A4_90, -54, 2437000000)
    writer.on_scan(Scan(1.0, (reading,), (Range(A4_90, 7.836, 0.07),)))
    assert out.getvalue().splitlines() == ["1.000000  AP-8242 -54 7.84m  AP-8252 -  AP-Lab -"]
    table = ScreenWriter(CONFIG, FakeTty(), max_rate_hz=1e9)
    assert "range m" not in table.table(1.0)  # a radio that does not range: the usual table
    table.on_scan(Scan(1.0, (reading,), (Range(A4_90, 7.836, 0.07),)))
    rows = table.table(1.0).split("\n")
    assert "range m" in rows[2]
    assert rows[3].split()[:6] == ["AP-8242", A4_90, "-54", "2437", "0.0", "7.84"]
    assert rows[4].split()[:6] == ["AP-8252", A0_00, "-", "-", "-", "-\x1b[K"]  # no range either
