"""Numbers and names the suction kernel and its NumPy reference share (docs/grippers/suction.md)."""

from __future__ import annotations

import numpy as np

# Why a cup does not seal: bits of the `failure` output (0 = sealed).
NO_TARGET = 1  # the centre is on the table or outside the scene
RING_OFF_TARGET = 2  # a lip vertex finds no surface, or lands on another object or the table
STRAIN = 4  # a perimeter, flexion or cone spring is stretched or compressed past the strain limit
COLLISION = 8  # the cone passes through the scene
HOLE = 16  # the surface inside the lip drops away (a hole, an edge) or belongs to something else
FAILURES = {NO_TARGET: "no target", RING_OFF_TARGET: "lip off the target", STRAIN: "strain", COLLISION: "cone collision", HOLE: "hole inside the lip"}

MAX_STRAIN = 10.0  # reported strains are clipped here


def ring_directions(n: int) -> np.ndarray:
    """(n, 2) float32 (cos θ_i, sin θ_i), θ_i = 2π i / n in float32: the one table both implementations use."""
    theta = np.arange(n, dtype=np.float32) * np.float32(2.0 * np.pi / n)
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1).astype(np.float32)
