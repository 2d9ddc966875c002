"""Checks of convex collision pieces against the points they must cover (shared by the settle and merge tests)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull


def outside_pieces_m(points: np.ndarray, pieces) -> float:
    """How far the farthest of `points` (N, 3) lies outside every convex piece (each an (M, 3) vertex array),
    metres; 0 if each point is inside one."""
    outside = np.full(len(points), np.inf)
    for vertices in pieces:
        planes = ConvexHull(vertices).equations
        outside = np.minimum(outside, (points @ planes[:, :3].T + planes[:, 3]).max(axis=1))
    return float(max(outside.max(), 0.0))
