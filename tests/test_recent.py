"""The reading memory: each AP's latest reading for a bounded age, per scan and over a whole
recording, the same either way."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from driverwom.positioning.recent import RecentReadings, inflate_sigma, remember

NAN = math.nan


def test_a_reading_is_kept_until_it_is_too_old_then_dropped():
    memory = RecentReadings(2, max_age_s=0.5)
    freq = np.array([2412e6, 2437e6])
    rssi, f, age = memory.update(10.0, np.array([-50.0, NAN]), freq, np.array([0.05, 0.0]))
    assert rssi.tolist()[0] == -50.0 and math.isnan(rssi[1]) and age[0] == 0.05
    rssi, f, age = memory.update(10.3, np.array([NAN, -60.0]), np.full(2, NAN))
    assert rssi.tolist() == [-50.0, -60.0] and f[0] == 2412e6
    assert age == pytest.approx([0.35, 0.0])  # the radio's 0.05 s plus 0.3 s since its scan
    rssi, _, age = memory.update(10.46, np.full(2, NAN), np.full(2, NAN))
    assert math.isnan(rssi[0]) and math.isnan(age[0])  # 0.51 s old: dropped
    assert rssi[1] == -60.0 and age[1] == pytest.approx(0.16)
    rssi, _, _ = memory.update(10.2, np.full(2, NAN), np.full(2, NAN))
    assert np.isnan(rssi).all()  # the clock stepped back: nothing stored is trusted


def test_a_mac_heard_again_replaces_its_reading():
    memory = RecentReadings(1)
    memory.update(0.0, np.array([-40.0]), np.array([2412e6]))
    rssi, _, age = memory.update(0.1, np.array([-70.0]), np.array([2412e6]), np.array([0.02]))
    assert rssi[0] == -70.0 and age[0] == 0.02
    rssi, _, age = memory.update(0.2, np.array([NAN]), np.array([NAN]))
    assert rssi[0] == -70.0 and age[0] == pytest.approx(0.12)


def test_a_row_that_can_position_alone_is_left_alone():
    memory = RecentReadings(4, min_aps=3)
    memory.update(0.0, np.array([-40.0, -50.0, -60.0, -70.0]), np.zeros(4))
    rssi, _, _ = memory.update(0.1, np.array([-41.0, -51.0, -61.0, NAN]), np.zeros(4))
    assert math.isnan(rssi[3])  # three fresh readings: AP 3's old one is not added
    rssi, _, _ = memory.update(0.2, np.array([-42.0, NAN, NAN, NAN]), np.zeros(4))
    assert rssi.tolist() == [-42.0, -51.0, -61.0, -70.0]  # too few: completed


def test_zero_max_age_is_each_scan_alone_and_bad_ages_count_as_new():
    memory = RecentReadings(2, max_age_s=0.0)
    memory.update(0.0, np.array([-40.0, -50.0]), np.zeros(2))
    rssi, _, _ = memory.update(0.0001, np.array([NAN, -55.0]), np.zeros(2))
    assert math.isnan(rssi[0]) and rssi[1] == -55.0
    _, _, age = RecentReadings(3).update(
        1.0, np.array([-1.0, -2.0, -3.0]), np.zeros(3), np.array([NAN, -4.0, math.inf])
    )
    assert age.tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="max_age_s"):
        RecentReadings(1, max_age_s=-1.0)


def test_older_readings_weigh_less():
    sigma = inflate_sigma(np.array([2.0, 2.0, NAN]), np.array([0.0, 0.4, NAN]), speed_ms=1.5)
    assert sigma[0] == 2.0 and sigma[1] == pytest.approx(math.hypot(2.0, 0.6))
    assert math.isnan(sigma[2])


rows = st.integers(0, 40)


@st.composite
def recordings(draw):
    m, n = draw(rows), draw(st.integers(1, 4))
    steps = draw(hnp.arrays(float, m, elements=st.sampled_from([0.0, 0.05, 0.1, 0.25, 0.7, -1.0])))
    times = 100.0 + np.cumsum(steps)
    heard = draw(hnp.arrays(bool, (m, n)))
    rssi = np.where(heard, -draw(hnp.arrays(float, (m, n), elements=st.integers(30, 95))), NAN)
    freq = draw(hnp.arrays(float, (m, n), elements=st.sampled_from([2412e6, 2437e6, NAN])))
    ages = st.one_of(st.floats(0, 1), st.sampled_from([NAN, -0.1, math.inf]))
    age = draw(hnp.arrays(float, (m, n), elements=ages))
    return times, rssi, freq, age


@settings(max_examples=200, deadline=None)
@given(recordings(), st.sampled_from([0.0, 0.1, 0.3, 0.6, 2.0]), st.integers(0, 5))
def test_the_batch_form_is_the_per_scan_form(rec, max_age_s, min_aps):
    """``evaluate`` (a whole recording) uses exactly the readings the daemon (scan by scan)
    uses, whatever the ages and however the clock moves."""
    times, rssi, freq, age = rec
    batch = remember(times, rssi, freq, age, max_age_s, min_aps)
    memory = RecentReadings(rssi.shape[1], max_age_s, min_aps)
    for i, t in enumerate(times):
        one = memory.update(float(t), rssi[i], freq[i], age[i])
        for got, want in zip(one, batch, strict=True):
            np.testing.assert_array_equal(got, want[i])
    # every kept reading is young enough, or from the row's own scan
    kept_age = batch[2][~np.isfinite(rssi) & np.isfinite(batch[0])]
    assert np.all(kept_age <= max_age_s)
    assert np.all(np.isfinite(batch[0]) >= np.isfinite(rssi))
    full = np.isfinite(rssi).sum(axis=1) >= min_aps
    np.testing.assert_array_equal(np.isfinite(batch[0][full]), np.isfinite(rssi[full]))
