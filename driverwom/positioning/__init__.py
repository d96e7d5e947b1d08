"""The positioning engine: RSSI -> distance -> position -> filtered position -> room.

Report sections 3.5-3.7 as a library used alike by the daemon (``Engine.update`` per scan) and
by ``driverwom evaluate``/``calibrate`` (the vectorised ``distances``/``solve_batch``/
``filter_batch``).
"""

from .pathloss import MODELS, ITUIndoor, LogDistance, distances, link_loss_db, model_for
from .trilateration import (
    METHODS,
    BatchResult,
    Fix,
    coordinate_free,
    gauss_newton,
    linear,
    ml_rssi,
    solve_batch,
)

DEFAULT_MODEL = "itu"
DEFAULT_METHOD = "gauss-newton"
DEFAULT_FILTER = "kalman"

__all__ = [
    "DEFAULT_FILTER",
    "DEFAULT_METHOD",
    "DEFAULT_MODEL",
    "METHODS",
    "MODELS",
    "BatchResult",
    "Fix",
    "ITUIndoor",
    "LogDistance",
    "coordinate_free",
    "distances",
    "gauss_newton",
    "linear",
    "link_loss_db",
    "ml_rssi",
    "model_for",
    "solve_batch",
]
