"""A position estimate with known values, shaped like the engine's Estimate, for payload tests."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class Est:
    timestamp: float = 1700000000.25
    fix: bool = True
    x: float | None = 1.5
    y: float | None = -2.0
    z: float | None = 1.0
    cov: Any = ((0.25, 0.01, 0.0), (0.01, 0.36, 0.0), (0.0, 0.0, 9.0))
    method: str = "trilateration"
    aps: tuple[str, ...] = ("00:07:0E:15:A4:90", "00:07:0E:15:A4:91")
    zone: str | None = "hallway"
