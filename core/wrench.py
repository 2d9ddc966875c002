"""Wrench resistance (Dex-Net 3.0): by how much a grasp's available wrenches exceed the load on its target.

The load is the target's weight acting at its mass centre, alone and with each wrench of a small
disturbance set added (forces and torques of a fraction of the weight along every world axis, as an
arm's accelerations and knocks would add). A grasp resists a load wrench w when the wrench -w it must
apply lies in its `biggrasp.grasps.WrenchLimits` polytope; its margin is the largest factor s by which
the load can be multiplied and still be resisted: s = min over the polytope's rows k with
A_k · (u ⊙ scale) > 0 of limit_k / (A_k · (u ⊙ scale)), u = -w in the grasp frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.grasps import WrenchLimits

STANDARD_GRAVITY_M_S2 = 9.80665
MAX_MARGIN = 1.0e6  # a load no row limits (a zero load) has this margin
_CHUNK = 4096  # grasps per vectorised block


class DisturbanceConfig(Config):
    """The disturbance set added to the weight (ours; Dex-Net 3.0 perturbs poses and parameters instead)."""

    force_fraction: float = Field(0.2, ge=0.0, le=10.0, description="disturbance forces along ±x, ±y, ±z (world) of this fraction of m g, at the mass centre")
    lever_m: float = Field(0.02, ge=0.0, le=1.0, description="disturbance torques about ±x, ±y, ±z of force_fraction · m g times this lever, N m per N")


def load_wrenches(
    origin: np.ndarray, frame: np.ndarray, targets: np.ndarray, masses_kg: Mapping[int, float], centres_m: Mapping[int, np.ndarray],
    disturbances: DisturbanceConfig | None = None,
) -> np.ndarray:
    """The wrenches each grasp must apply to hold its target: (G, D, 6) float64 in the grasp frame about `origin`.

    Parameters
    ----------
    origin : (G, 3) world points the torques are taken about, metres.
    frame : (G, 3, 3) grasp frames (columns x, y, z in world).
    targets : (G,) object ids; grasps on no object (< 1) or an object without mass get a zero load.
    masses_kg, centres_m : object id -> mass (kg) and world mass centre (3,) (m).
    disturbances : None for the weight alone (D = 1); else D = 13: the weight, then the weight plus each
        of the 12 disturbance wrenches (forces +x, -x, +y, -y, +z, -z, then torques in the same order).
    """
    origin = np.asarray(origin, dtype=np.float64)
    frame = np.asarray(frame, dtype=np.float64)
    targets = np.asarray(targets)
    g = len(origin)
    mass = np.zeros(g)
    centre = np.zeros((g, 3))
    for oid in np.unique(targets):
        if oid >= 1 and int(oid) in masses_kg:
            where = targets == oid
            mass[where] = masses_kg[int(oid)]
            centre[where] = np.asarray(centres_m[int(oid)], dtype=np.float64)
    weight = mass * STANDARD_GRAVITY_M_S2
    forces = [np.zeros((g, 3))]
    torques = [np.zeros((g, 3))]
    if disturbances is not None:
        f_d = disturbances.force_fraction * weight
        t_d = f_d * disturbances.lever_m
        for axis in range(3):
            for sign in (1.0, -1.0):
                e = np.zeros((g, 3))
                e[:, axis] = sign * f_d
                forces.append(e)
                torques.append(np.zeros((g, 3)))
        for axis in range(3):
            for sign in (1.0, -1.0):
                e = np.zeros((g, 3))
                e[:, axis] = sign * t_d
                forces.append(np.zeros((g, 3)))
                torques.append(e)
    gravity = np.zeros((g, 3))
    gravity[:, 2] = -weight
    lever = centre - origin
    out = np.zeros((g, len(forces), 6))
    for d, (df, dt) in enumerate(zip(forces, torques)):
        F = gravity + df  # external force at the mass centre, world
        T = np.cross(lever, F) + dt  # its torque about the origin, world
        out[:, d, :3] = np.einsum("gji,gj->gi", frame, -F)
        out[:, d, 3:] = np.einsum("gji,gj->gi", frame, -T)
    out[mass <= 0] = 0.0
    return out


def wrench_margins(limits: WrenchLimits, loads: np.ndarray) -> np.ndarray:
    """The margin of every grasp against its worst load: (G,) float64 in [0, MAX_MARGIN].

    Parameters
    ----------
    limits : the grasps' wrench polytopes.
    loads : (G, D, 6) wrenches the grasps must apply (`load_wrenches`), in their frames.

    A grasp whose polytope does not hold the zero wrench (a negative limit) has margin 0.
    """
    loads = np.asarray(loads, dtype=np.float64)
    g = len(limits.origin)
    if loads.ndim != 3 or loads.shape[0] != g or loads.shape[2] != 6:
        raise ValueError(f"loads must be ({g}, D, 6), got {loads.shape}")
    out = np.empty(g)
    for start in range(0, g, _CHUNK):
        stop = min(g, start + _CHUNK)
        u = loads[start:stop] * limits.scale[start:stop, None, :]
        den = u @ limits.A.T  # (B, D, K)
        limit = limits.limits_of(start, stop)[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(den > 1e-12, limit / den, np.inf)
        margin = np.minimum(ratio.min(axis=(1, 2)), MAX_MARGIN)
        out[start:stop] = np.where((limit < 0).any(axis=(1, 2)), 0.0, margin)
    return out


def friction_polygon(sides: int = 8) -> tuple[np.ndarray, float]:
    """Facet normals (sides, 2) of the regular polygon inscribed in the unit circle with a vertex on each
    axis, and the facets' distance from the centre: n_k · t <= R cos(π / sides) approximates |t| <= R from
    inside (exact along the axes and the diagonals for 8 sides)."""
    angles = (2.0 * np.arange(sides) + 1.0) * np.pi / sides
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1), float(np.cos(np.pi / sides))
