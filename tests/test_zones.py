"""Orientation answers: which zone holds a point, which named place is nearest."""

import math
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from driverwom.config import load_config, parse_config
from driverwom.positioning.zones import inside, nearest_place, zone_of

FLOOR8 = Path(__file__).resolve().parents[1] / "etc" / "driverwom" / "floor8.xml"
L_SHAPE = ((0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10))


def test_floor8_rooms():
    site = load_config(FLOOR8)
    assert zone_of(site, 20.0, 10.0).name == "Hallway"
    assert zone_of(site, 25.0, 5.0).name == "Lab"
    assert zone_of(site, 5.0, 5.0) is None
    assert zone_of(site, math.nan, 5.0) is None


def test_concave_polygon():
    assert inside(L_SHAPE, 2.0, 8.0) and inside(L_SHAPE, 8.0, 2.0)
    assert not inside(L_SHAPE, 8.0, 8.0)  # the notch of the L
    assert not inside(L_SHAPE, -1.0, 2.0) and not inside(L_SHAPE, 2.0, 11.0)


@given(x=st.floats(-20, 20), y=st.floats(-20, 20))
def test_rectangle_membership_matches_its_bounds(x, y):
    rect = ((-5.0, -3.0), (7.0, -3.0), (7.0, 2.0), (-5.0, 2.0))
    on_edge = x in (-5.0, 7.0) or y in (-3.0, 2.0)
    if not on_edge:
        assert inside(rect, x, y) == (-5 < x < 7 and -3 < y < 2)


def test_nearest_place_with_and_without_filter():
    site = load_config(FLOOR8)
    place, dist = nearest_place(site, 18.0, 9.0)
    assert place.name == "Workplace by door (8242)" and dist == 1.0
    place, dist = nearest_place(site, 18.0, 9.0, name_contains="RECHARGER")
    assert place.name == "Recharger" and dist == math.hypot(26 - 18, 2 - 9)
    assert nearest_place(site, 18.0, 9.0, name_contains="coffee") == (None, math.inf)
    assert nearest_place(site, math.nan, 9.0) == (None, math.inf)


def test_site_without_zones_or_places():
    site = parse_config(b"""<AP-config><AP><ID>00:00:00:00:00:01</ID><X>0</X><Y>0</Y><Z>0</Z>
        <AntenneGain>2</AntenneGain><Power>20</Power></AP></AP-config>""")
    assert zone_of(site, 1.0, 1.0) is None
    assert nearest_place(site, 1.0, 1.0) == (None, math.inf)
