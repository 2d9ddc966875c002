"""A graspable object: its mesh at one scale, mass properties and stable resting poses."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import trimesh
from pydantic import Field

from biggrasp.config import Config


class ObjectSource(Config):
    """Where an object comes from, enough to rebuild it exactly in a later stage.

    `object_set` names the registered object set (``builtin`` or ``folder``); `key` is the recipe name
    for procedural objects or the mesh file path for folders; `params` are recipe parameters;
    `sha256` fingerprints the mesh file so a changed file is detected.
    """

    object_set: str = Field(description="registered object-set kind, e.g. 'builtin' or 'folder'")
    key: str = Field(min_length=1, description="recipe name or mesh file path")
    params: dict[str, float] = Field(default_factory=dict, description="recipe parameters (SI units)")
    sha256: str | None = Field(None, description="hash of the mesh file, for folder objects")


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """One object at one scale, ready to place.

    Attributes
    ----------
    name : readable name, e.g. ``mug`` or ``025_mug``.
    source : how to rebuild it.
    scale : uniform factor applied to the source mesh (paper: 0.5, 0.75 or 1.0).
    mesh : watertight triangle mesh in metres, object frame (the source frame scaled about its origin).
    density_kg_m3 : uniform density used for the mass properties.
    mass_kg : mass, kg.
    centre_of_mass : (3,) float64, metres, object frame.
    stable_poses : (P, 4, 4) float64 transforms that put the object at rest on the plane z = 0, most
        probable first (trimesh's quasi-static drop probabilities).
    stable_probabilities : (P,) float64, summing to 1.
    convex_parts : convex meshes whose union is `mesh`, when the object was built from them (built-in
        objects); empty for meshes loaded from files.
    """

    name: str
    source: ObjectSource
    scale: float
    mesh: trimesh.Trimesh
    density_kg_m3: float
    mass_kg: float
    centre_of_mass: np.ndarray
    stable_poses: np.ndarray
    stable_probabilities: np.ndarray
    convex_parts: tuple[trimesh.Trimesh, ...] = field(default=())

    @cached_property
    def key(self) -> str:
        """Content hash of the scaled mesh: identifies the object's geometry in caches (computed once)."""
        return mesh_fingerprint(self.mesh)

    @property
    def vertices(self) -> np.ndarray:
        return np.asarray(self.mesh.vertices)

    @property
    def faces(self) -> np.ndarray:
        return np.asarray(self.mesh.faces)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for records and listings."""
        return {
            "name": self.name,
            "source": self.source.model_dump(),
            "scale": self.scale,
            "mass_kg": self.mass_kg,
            "centre_of_mass_m": self.centre_of_mass.tolist(),
            "extents_m": self.mesh.extents.tolist(),
            "faces": int(len(self.mesh.faces)),
            "stable_poses": int(len(self.stable_poses)),
        }


def mesh_fingerprint(mesh: trimesh.Trimesh) -> str:
    """sha256 of the vertex and face arrays (float64 / int64), as hex."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()
