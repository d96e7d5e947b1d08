"""The simulated radio hears the APs as the kernel's channel sweep delivers them: what the
harness measured (docs/kernel.md) is what ``-w sim`` shows."""

from pathlib import Path

import numpy as np
import pytest

from driverwom.config import load_config, parse_config
from driverwom.sim import SimParams, SimSpecError, simulate
from driverwom.sim.simulator import Simulator
from driverwom.sim.sweep import ChannelSweep

FLOOR8 = Path(__file__).resolve().parents[1] / "etc" / "driverwom" / "floor8.xml"


@pytest.fixture(scope="module")
def floor8():
    return load_config(FLOOR8)


def one_channel_site():
    aps = "".join(
        f"<AP><ID>00:00:00:00:00:0{i}</ID><X>{x}</X><Y>{y}</Y><Z>2</Z><AntenneGain>2</AntenneGain>"
        f"<Power>20</Power><Freq>2437000000</Freq></AP>"
        for i, (x, y) in enumerate([(0, 0), (6, 0), (3, 5)], start=1)
    )
    return parse_config(f"<AP-config>{aps}</AP-config>".encode())


def test_three_channels_each_ap_in_period_over_cycle_of_the_rows_none_with_all(floor8):
    """floor8's APs are on channels 1, 6 and 11: a row holds the APs whose channel was
    visited in the last 0.1 s, so each AP is fresh in period / cycle of the rows, as on the
    harness, and never all three (three dwells do not fit in one period)."""
    p = SimParams(dropout=0.0, weak_dropout=0.0)  # at the workplace every visit is heard
    rec = simulate(floor8, "static", n_scans=900, params=p)
    heard = np.isfinite(rec.rssi)
    cycle = p.scan_fixed_s + 3 * p.dwell_s
    assert heard.mean(axis=0) == pytest.approx(np.full(3, 0.1 / cycle), abs=0.03)
    assert not heard.all(axis=1).any()
    assert heard.any(axis=1).mean() > 0.9  # the gap between two scans is about one period
    ages = np.array([r.age_s for s in rec.scans for r in s.readings])
    assert ages.min() >= 0 and ages.max() <= 0.1 + 1e-9  # visited since the previous row


def test_one_channel_nearly_every_row_holds_every_ap():
    """One channel: a scan lasts about one period, so a row misses the APs only when a slow
    scan leaves a period without a visit (the harness: 96 % of rows hold all three)."""
    site = one_channel_site()
    rec = simulate(site, "static", n_scans=600, params=SimParams(dropout=0.0, weak_dropout=0.0))
    assert not np.isfinite(rec.rssi[0]).any()  # nothing visited yet when the first row leaves
    assert np.isfinite(rec.rssi[1:]).all(axis=1).mean() >= 0.95


def test_ideal_sweep_hears_every_ap_in_every_row(floor8):
    p = SimParams(dropout=0.0, weak_dropout=0.0)
    ideal = simulate(floor8, "static,sweep=ideal", n_scans=100, params=p)
    assert np.isfinite(ideal.rssi).all()
    kernel = simulate(floor8, "static", n_scans=100, params=p)
    both = np.isfinite(kernel.rssi)
    # the same world: where the sweep delivers a reading it is the ideal radio's
    np.testing.assert_array_equal(kernel.rssi[both], ideal.rssi[both])


def test_the_schedule_does_not_depend_on_how_rows_are_asked_for(floor8):
    p = SimParams()
    t = np.arange(700) * 0.1
    whole = ChannelSweep(np.array([2412e6, 2437e6, 2462e6]), p, np.random.default_rng(5))
    parts = ChannelSweep(np.array([2412e6, 2437e6, 2462e6]), p, np.random.default_rng(5))
    new, age = whole.fresh(t)
    pieces = [parts.fresh(chunk) for chunk in np.array_split(t, [1, 10, 11, 300, 650])]
    np.testing.assert_array_equal(new, np.concatenate([a for a, _ in pieces]))
    np.testing.assert_array_equal(age, np.concatenate([b for _, b in pieces]))
    sim = Simulator(floor8, "walk,seed=3")
    blocks = [sim.sample(chunk) for chunk in np.array_split(t, 7)]
    once = Simulator(floor8, "walk,seed=3").sample(t)
    np.testing.assert_array_equal(np.concatenate([b[1] for b in blocks]), once[1])
    np.testing.assert_array_equal(np.concatenate([b[2] for b in blocks]), once[2])


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("static,sweep=fast", "sim: sweep='fast': expected one of kernel, ideal"),
        ("static,dwell_s=0", "sim: dwell_s=0.0 is out of range (0.001..10)"),
        ("static,sweep_jitter_s=1", "sim: sweep_jitter_s=1.0 is above dwell_s=0.062"),
        ("static,dwell_s=1e-6", "sim: dwell_s=1e-06 is out of range (0.001..10)"),
    ],
)
def test_bad_sweep_options_are_one_line(floor8, spec, message):
    with pytest.raises(SimSpecError) as info:
        Simulator(floor8, spec)
    assert str(info.value) == message


def test_a_negative_zero_option_is_zero(floor8):
    """Hypothesis found ``sweep_jitter_s=-0`` accepted by the bounds (-0.0 == 0.0) and then
    refused by numpy's uniform(0.0, -0.0): the parsed value carries no sign on zero."""
    scans = simulate(floor8, "static,sweep_jitter_s=-0", n_scans=20).scans
    assert len(scans) == 20
