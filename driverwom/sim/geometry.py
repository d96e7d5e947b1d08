"""Which walls lie between each AP and each receiver position (2-D, plan view).

Walls are vertical, so whether the direct ray passes through one is a question about the
floor plan only: does segment AP-receiver properly cross segment wall? Everything is broadcast
over (positions, APs, walls) at once, so a whole recording costs a handful of array operations.
"""

from __future__ import annotations

import numpy as np

from ..config import Wall


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def crossings(aps_xy: np.ndarray, rx_xy: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Boolean (n, m, w): does the ray from AP j to receiver position i cross wall k?

    ``aps_xy`` (m, 2), ``rx_xy`` (n, 2), ``walls`` (w, 4) as x1, y1, x2, y2. Only proper
    crossings count: a receiver standing exactly on a wall's line is on one side or the other,
    not inside it.
    """
    ax, ay = aps_xy[None, :, None, 0], aps_xy[None, :, None, 1]
    px, py = rx_xy[:, None, None, 0], rx_xy[:, None, None, 1]
    x1, y1, x2, y2 = (walls[None, None, :, k] for k in range(4))
    wx, wy = x2 - x1, y2 - y1
    side_ap = _cross(wx, wy, ax - x1, ay - y1)
    side_rx = _cross(wx, wy, px - x1, py - y1)
    rx_dx, rx_dy = px - ax, py - ay
    side_1 = _cross(rx_dx, rx_dy, x1 - ax, y1 - ay)
    side_2 = _cross(rx_dx, rx_dy, x2 - ax, y2 - ay)
    return (side_ap * side_rx < 0) & (side_1 * side_2 < 0)


class WallMap:
    """The site's walls as arrays, ready to be tested against many rays at once."""

    def __init__(self, walls: tuple[Wall, ...]) -> None:
        self.segments = np.array([(w.x1, w.y1, w.x2, w.y2) for w in walls], float).reshape(-1, 4)
        self.loss_db = np.array([w.loss_db for w in walls], float)

    def losses(self, aps_xy: np.ndarray, rx_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(loss dB, walls crossed), both (n, m)."""
        n, m = len(rx_xy), len(aps_xy)
        if not len(self.loss_db):
            return np.zeros((n, m)), np.zeros((n, m), int)
        hit = crossings(aps_xy, rx_xy, self.segments)
        return hit @ self.loss_db, hit.sum(axis=2)
