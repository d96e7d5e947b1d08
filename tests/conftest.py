"""Fixtures every test module may ask for; the shared helpers themselves live in ``helpers/``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from helpers.paths import DatasetsMissing, dataset_recordings, shared_datasets
from hypothesis import settings

# CI (CI=true) draws the same examples every run, so a green run stays green; a developer's runs
# keep drawing new ones and so keep finding new cases.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def datasets() -> Path:
    """The shared real datasets; a test that needs them is skipped, with the place it looked,
    on a machine that does not have them."""
    try:
        return shared_datasets()
    except DatasetsMissing as missing:
        pytest.skip(str(missing))


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """A test taking ``dataset_recording`` runs once per recording of the shared datasets, or is
    skipped once with the reason when they are absent (never passes over an empty list)."""
    if "dataset_recording" not in metafunc.fixturenames:
        return
    try:
        recordings = dataset_recordings(shared_datasets())
    except DatasetsMissing as missing:
        skipped = pytest.param(None, marks=pytest.mark.skip(reason=str(missing)))
        metafunc.parametrize("dataset_recording", [skipped])
        return
    metafunc.parametrize(
        "dataset_recording", recordings, ids=[f"{p.parent.name}/{p.name}" for p in recordings]
    )
