"""The kernel guest, booted once per pytest session and shared by every scenario.

``make test`` (plain ``pytest``) never collects this folder: the guest costs minutes of CPU.
It runs when named: ``make test-kernel`` = ``pytest tests/kernel``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import harness
import pytest
from kernel_site import SCANNER, SPREAD

HERE = Path(__file__).resolve().parent


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    named = [Path(a.split("::")[0]).resolve() for a in config.args]
    if any(p == HERE or HERE in p.parents for p in named):
        return None
    return True


SUMMARY: list[str] = []


@pytest.fixture(scope="session")
def summary() -> list[str]:
    """Lines the scenarios measured; printed after the run (and saved in the job folder)."""
    return SUMMARY


def _booted(meta: str) -> Iterator[harness.Guest]:
    try:
        prepared = harness.setup(meta)
    except harness.Unavailable as why:
        pytest.skip(f"kernel guest unavailable: {why}")
    job = Path(tempfile.mkdtemp(prefix="driverwom-kernel-"))
    os.chmod(job, 0o777)  # the unprivileged scenarios write here too
    vm = harness.Guest(prepared, job)
    SUMMARY.append(
        f"harness: setup {prepared.seconds:.1f} s, boot to ready {vm.boot_seconds:.1f} s, "
        f"kernel {prepared.kernel.kver}, job folder {job}"
    )
    try:
        yield vm
    finally:
        vm.close()
        (job / "summary.txt").write_text("\n".join(SUMMARY) + "\n")


@pytest.fixture(scope="session")
def guest() -> Iterator[harness.Guest]:
    yield from _booted(harness.KERNEL_META)


@pytest.fixture(scope="module")
def pmsr_guest() -> Iterator[harness.Guest]:
    """A guest of the kernel whose hwsim ranges (FTM), for one module's scenarios: booted and
    gone with it, so at most one more QEMU runs beside the session's."""
    yield from _booted(harness.PMSR_KERNEL_META)


@pytest.fixture(scope="session")
def dwell(guest: harness.Guest, summary: list[str]) -> dict[str, float]:
    """Median seconds from trigger to NEW_SCAN_RESULTS on this kernel, with nothing else
    running: one channel, and the three of ``SPREAD``. The limits of the scenarios."""
    starts = "\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SPREAD)
    out = guest.run(
        f"{starts}\n$PY {HERE / 'guest_dwell.py'} {SCANNER} 15\nstop_all_aps", timeout=150
    ).check()
    measured = json.loads(out.out)
    one, three = measured["1"]["median"], measured["3"]["median"]
    summary.append(
        f"dwell: one-channel scan {one * 1000:.0f} ms, three-channel scan {three * 1000:.0f} ms "
        f"(min {measured['3']['min'] * 1000:.0f}, max {measured['3']['max'] * 1000:.0f}); "
        f"per extra channel {(three - one) / 2 * 1000:.0f} ms, fixed part "
        f"{(one - (three - one) / 2) * 1000:.0f} ms"
    )
    return {"one": one, "three": three}


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if SUMMARY:
        terminalreporter.section("kernel harness summary")
        for line in SUMMARY:
            terminalreporter.write_line(line)
