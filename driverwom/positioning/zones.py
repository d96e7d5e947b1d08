"""Orientation, the use the report found realistic (3.8.3): which room, which named place.

Zones are the config's ``<Zones>`` polygons, places its ``<Places>`` points, both in metres.
Plain Python on purpose: a zone has a handful of corners and one point is asked per scan,
where numpy's per-call overhead would cost more than the arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..config import Place, SiteConfig, Zone


def inside(polygon: Sequence[tuple[float, float]], x: float, y: float) -> bool:
    """Even-odd rule (ray casting). A point exactly on an edge may fall either side: zones
    meet at walls, and a position estimate is never that exact."""
    hit = False
    x1, y1 = polygon[-1]
    for x2, y2 in polygon:
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            hit = not hit
        x1, y1 = x2, y2
    return hit


def zone_of(site: SiteConfig, x: float, y: float) -> Zone | None:
    """The first zone of the config that holds (x, y), None outside all of them (or NaN)."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    for zone in site.zones:
        if inside(zone.polygon, x, y):
            return zone
    return None


def nearest_place(
    site: SiteConfig, x: float, y: float, name_contains: str | None = None
) -> tuple[Place | None, float]:
    """The named place nearest to (x, y) in the horizontal plane and its distance in metres;
    ``name_contains`` (case-insensitive) narrows the choice, e.g. "recharger".
    ``(None, inf)`` when no place matches or the position is unknown."""
    needle = name_contains.lower() if name_contains else None
    best: tuple[Place | None, float] = (None, math.inf)
    if not (math.isfinite(x) and math.isfinite(y)):
        return best
    for place in site.places:
        if needle is not None and needle not in place.name.lower():
            continue
        dist = math.hypot(place.x - x, place.y - y)
        if dist < best[1]:
            best = (place, dist)
    return best
