"""Stable resting poses of a mesh on a plane, cached on disk per mesh.

Poses come from `trimesh.poses.compute_stable_poses` (quasi-static drop on the convex hull, with a
probability per resting facet) at scale 1; for a uniformly scaled mesh the rotations are the same and
the translations scale, so one cache entry serves every scale.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import trimesh

from biggrasp.disk_cache import load_arrays, save_arrays
from biggrasp.objects.model import mesh_fingerprint

MIN_PROBABILITY = 1.0e-3  # resting facets rarer than this are dropped; the rest is renormalised


def default_cache_dir() -> Path:
    """``$BIGGRASP_CACHE_DIR`` if set, else ``~/.cache/biggrasp``."""
    return Path(os.environ.get("BIGGRASP_CACHE_DIR", Path.home() / ".cache" / "biggrasp"))


def canonical_stable_poses(mesh: trimesh.Trimesh, centre_of_mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compute the resting poses of `mesh` (no cache).

    Each returned (4, 4) transform rotates the mesh onto a resting facet, puts its lowest point at
    z = 0 and its centre of mass on the z axis (x = y = 0).

    Returns
    -------
    poses : (P, 4, 4) float64, most probable first.
    probabilities : (P,) float64, summing to 1.
    """
    transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=centre_of_mass)
    keep = probs >= MIN_PROBABILITY
    if not keep.any():
        keep = probs == probs.max()
    transforms, probs = np.asarray(transforms)[keep], np.asarray(probs)[keep]
    order = np.argsort(-probs, kind="stable")
    poses = []
    for T in transforms[order]:
        R = T[:3, :3]
        rotated = mesh.vertices @ R.T
        com = R @ centre_of_mass
        P = np.eye(4)
        P[:3, :3] = R
        P[:3, 3] = (-com[0], -com[1], -rotated[:, 2].min())
        poses.append(P)
    p = probs[order]
    return np.array(poses), p / p.sum()


def stable_poses(
    mesh: trimesh.Trimesh, centre_of_mass: np.ndarray, scale: float, cache_dir: Path | None
) -> tuple[np.ndarray, np.ndarray]:
    """Resting poses of `mesh` scaled by `scale` about its origin (see `canonical_stable_poses`).

    `mesh` and `centre_of_mass` are at scale 1. With a `cache_dir`, results are stored in
    ``<cache_dir>/stable_poses/<sha256 of mesh and mass centre>.npz`` and reused; a corrupt cache file
    is recomputed.
    """
    path, cached = None, None
    if cache_dir is not None:
        key = hashlib.sha256(mesh_fingerprint(mesh).encode() + np.asarray(centre_of_mass, dtype=np.float64).tobytes())
        path = Path(cache_dir) / "stable_poses" / f"{key.hexdigest()}.npz"
        cached = load_arrays(path, ("poses", "probabilities"))
    if cached is not None:
        poses, probs = cached["poses"], cached["probabilities"]
    else:
        poses, probs = canonical_stable_poses(mesh, centre_of_mass)
        if path is not None:
            save_arrays(path, poses=poses, probabilities=probs)
    scaled = poses.copy()
    scaled[:, :3, 3] *= scale
    return scaled, probs
