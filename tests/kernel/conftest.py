"""The kernel guest, booted once per pytest session and shared by every scenario.

``make test`` (plain ``pytest``) never collects this folder: the guest costs minutes of CPU.
It runs when named: ``make test-kernel`` = ``pytest tests/kernel``.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import harness
import pytest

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


@pytest.fixture(scope="session")
def guest() -> Iterator[harness.Guest]:
    try:
        prepared = harness.setup()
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


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if SUMMARY:
        terminalreporter.section("kernel harness summary")
        for line in SUMMARY:
            terminalreporter.write_line(line)
