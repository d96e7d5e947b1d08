"""Hardware backends by name, python-can style: ``sim`` (default), ``mock``, or any
``"module:Class"`` implementing ``JiwyHardware`` (that is all a real I/O backend needs)."""

from __future__ import annotations

import pkgutil
import time
from collections.abc import Callable
from typing import Any

from .base import HardwareError, JiwyHardware

BACKENDS = {
    "sim": "driverwom.jiwy.hardware.sim:SimJiwy",
    "mock": "driverwom.jiwy.hardware.mock:MockJiwy",
}

__all__ = ["BACKENDS", "HardwareError", "JiwyHardware", "open_hardware"]


def open_hardware(
    backend: str,
    options: dict[str, Any] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> JiwyHardware:
    """Instantiate ``backend`` with ``options`` as keywords (plus ``clock`` for the simulators)."""
    target = BACKENDS.get(backend, backend)
    if ":" not in target:
        raise HardwareError(
            f"unknown JIWY backend {backend!r}: use {', '.join(BACKENDS)} or 'module:Class'"
        )
    try:
        cls = pkgutil.resolve_name(target)
    except (ImportError, AttributeError, ValueError) as exc:
        raise HardwareError(f"cannot load JIWY backend {backend!r}: {exc}") from None
    kwargs = dict(options or {})
    if backend in BACKENDS:
        kwargs["clock"] = clock
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise HardwareError(f"JIWY backend {backend!r}: bad options: {exc}") from exc
