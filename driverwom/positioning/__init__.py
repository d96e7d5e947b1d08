"""The positioning engine: RSSI -> distance -> position -> filtered position -> room.

Report sections 3.5-3.7 as a library used alike by the daemon (``Engine.update`` per scan) and
by ``driverwom evaluate``/``calibrate`` (the vectorised ``distances``, ``solve_batch`` and
``filter_batch``). ``DEFAULT_*`` name the recommended combination (what ``evaluate`` measured
best on real recordings); ``Engine`` uses them when not told otherwise.
"""

DEFAULT_MODEL = "log-distance"
DEFAULT_METHOD = "gauss-newton"
DEFAULT_FILTER = "kalman"

from .engine import Engine, Estimate  # noqa: E402  (Engine reads the defaults above lazily)
from .kalman import FILTERS, ConstantVelocityKF, RssiEKF, filter_batch  # noqa: E402
from .pathloss import (  # noqa: E402
    MODELS,
    ITUIndoor,
    LinkBudget,
    LogDistance,
    distances,
    link_loss_db,
    model_for,
)
from .trilateration import (  # noqa: E402
    METHODS,
    BatchResult,
    Fix,
    Trilaterator,
    coordinate_free,
    gauss_newton,
    linear,
    ml_rssi,
    solve_batch,
)
from .zones import nearest_place, zone_of  # noqa: E402

__all__ = [
    "DEFAULT_FILTER",
    "DEFAULT_METHOD",
    "DEFAULT_MODEL",
    "FILTERS",
    "METHODS",
    "MODELS",
    "BatchResult",
    "ConstantVelocityKF",
    "Engine",
    "Estimate",
    "Fix",
    "ITUIndoor",
    "LinkBudget",
    "LogDistance",
    "RssiEKF",
    "Trilaterator",
    "coordinate_free",
    "distances",
    "filter_batch",
    "gauss_newton",
    "linear",
    "link_loss_db",
    "ml_rssi",
    "model_for",
    "nearest_place",
    "solve_batch",
    "zone_of",
]
