"""An engine ``Estimate`` as the ``PoseWithCovarianceStamped`` a ROS 2 consumer expects.

robot_localization (``pose0`` with x, y, ``two_d_mode``) and AMCL read the message like this:
stamp = when the scan was taken (not when it was sent, so a late message is still placed
right in time), identity orientation (WLAN gives no heading), x/y variances from the estimate
and a large variance for everything WLAN does not measure, so no filter trusts a made-up 0.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .cdr import IDENTITY, PoseWithCovarianceStamped
from .names import DEFAULT_FRAME_ID, UNMEASURED_VARIANCE


class EstimateLike(Protocol):
    """What the message needs of ``driverwom.positioning.engine.Estimate``."""

    @property
    def timestamp(self) -> float: ...
    @property
    def fix(self) -> bool: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def z(self) -> float: ...
    @property
    def cov(self) -> np.ndarray: ...


def stamp(t: float) -> tuple[int, int]:
    """Unix seconds -> (sec, nanosec) of builtin_interfaces/Time, nanosec always < 1e9.

    The fraction is taken before scaling (``t - floor(t)`` is exact), so no precision is lost
    to ``t * 1e9``, which a float at today's epoch cannot hold to the nanosecond."""
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        return sec + 1, nanosec - 1_000_000_000
    return sec, nanosec


def covariance(cov_xy: np.ndarray, unmeasured: float = UNMEASURED_VARIANCE) -> tuple[float, ...]:
    """The 6x6 row-major covariance: the estimate's x/y block, ``unmeasured`` on the other
    diagonal entries. An x/y block that is not finite (no covariance yet) is unmeasured too:
    a NaN in the message would poison every filter downstream."""
    full = np.zeros((6, 6))
    full[np.diag_indices(6)] = unmeasured
    block = np.asarray(cov_xy, dtype=float)
    if block.shape == (2, 2) and np.isfinite(block).all():
        full[:2, :2] = block
    return tuple(float(v) for v in full.ravel())


def pose_message(
    est: EstimateLike,
    frame_id: str = DEFAULT_FRAME_ID,
    unmeasured_variance: float = UNMEASURED_VARIANCE,
) -> PoseWithCovarianceStamped | None:
    """The message for ``est``, or None when it holds no position (nothing to publish)."""
    if not (est.fix and math.isfinite(est.x) and math.isfinite(est.y)):
        return None
    sec, nanosec = stamp(est.timestamp)
    z = est.z if math.isfinite(est.z) else 0.0
    return PoseWithCovarianceStamped(
        sec,
        nanosec,
        frame_id,
        (float(est.x), float(est.y), float(z)),
        IDENTITY,
        covariance(est.cov, unmeasured_variance),
    )
