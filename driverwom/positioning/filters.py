"""The filters the engine offers, by name, importing each one only when it is chosen.

The filterpy-based Kalman filters pull in scipy (tens of MB and a second of start-up); the
default grid filter needs only numpy. Naming a filter costs nothing; ``filter_class`` imports
its module. ``RSSI_FILTERS`` work on the scan's RSSI directly and need no trilateration method:
they go with the pseudo-method ``GRID_METHOD`` only.
"""

from __future__ import annotations

from importlib import import_module

GRID_METHOD = "grid"
FILTERS: dict[str, tuple[str, str] | None] = {
    "raw": None,
    "kalman": ("kalman", "ConstantVelocityKF"),
    "ekf-rssi": ("kalman", "RssiEKF"),
    "bayes-grid": ("grid", "GridFilter"),
}
RSSI_FILTERS = ("bayes-grid",)


def _check_known(name: str) -> None:
    if name not in FILTERS:
        raise ValueError(f"unknown filter {name!r}, expected one of {tuple(FILTERS)}")


def filter_class(name: str) -> type | None:
    """The class of filter ``name`` (None for "raw"), importing its module now."""
    _check_known(name)
    where = FILTERS[name]
    if where is None:
        return None
    module, cls = where
    return getattr(import_module(f"{__package__}.{module}"), cls)


def check_pair(method: str, filter_name: str) -> None:
    """A trilateration method with a fix/distance filter, or the grid with its own filter."""
    _check_known(filter_name)
    if (method == GRID_METHOD) != (filter_name in RSSI_FILTERS):
        raise ValueError(
            f"method {method!r} and filter {filter_name!r} do not go together: the "
            f"{GRID_METHOD!r} method is the {'/'.join(RSSI_FILTERS)} filter's own and needs "
            "no trilateration; the other filters need a trilateration method"
        )
