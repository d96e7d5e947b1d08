"""Orientation, the use the report found realistic (3.8.3): which room, which named place.

Zones are the config's ``<Zones>`` polygons, places its ``<Places>`` points, both in metres.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import Place, SiteConfig, Zone


def inside(polygon, x, y) -> np.ndarray:
    """Even-odd rule (ray casting) for points x, y (scalars or arrays); NaN is outside.

    A point exactly on an edge may fall either side: zones meet at walls, and a position
    estimate is never that exact."""
    poly = np.asarray(polygon, dtype=float)
    px, py = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    py_ = py[..., None]
    crosses = (y1 > py_) != (y2 > py_)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (py_ - y1) * (x2 - x1) / (y2 - y1)
    hits = crosses & (px[..., None] < x_at)
    return np.sum(hits, axis=-1) % 2 == 1


def zone_of(site: SiteConfig, x: float, y: float) -> Zone | None:
    """The first zone of the config that holds (x, y), None outside all of them (or NaN)."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    for zone in site.zones:
        if inside(zone.polygon, x, y):
            return zone
    return None


def nearest_place(site: SiteConfig, x: float, y: float,
                  name_contains: str | None = None) -> tuple[Place | None, float]:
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
