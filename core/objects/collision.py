"""Collision models for physics: the convex pieces an object is simulated with.

PhysX simulates moving bodies with convex shapes only. A built-in object is already a union of convex
parts (`ObjectModel.convex_parts`); neighbouring parts are merged into fewer pieces where the merged
piece stays within `DecompositionConfig.merge_fill_m` of the object (`objects.piece_merge`), computed
once per object and scale and cached on disk (``<cache_dir>/collision/merged-<sha256>.npz``). A mesh from
a file is split into convex pieces by CoACD (approximate convex decomposition, Wei et al., SIGGRAPH 2022),
which takes tens of seconds to minutes per mesh, so each decomposition is computed once and cached on disk:
``<cache_dir>/collision/<sha256>.npz``, keyed by the content of the mesh at scale 1 (vertices and faces)
and the CoACD settings. Other scales use the same pieces, scaled.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from pydantic import Field

from biggrasp.config import Config
from biggrasp.disk_cache import load_arrays, save_arrays
from biggrasp.errors import MeshError
from biggrasp.objects.hulls import PHYSX_MAX_HULL_VERTICES, enclosing_hull
from biggrasp.objects.model import ObjectModel, mesh_fingerprint

log = logging.getLogger(__name__)

CACHE_FOLDER = "collision"
CACHE_VERSION = 3  # part of every cache key: bump when the stored layout or its meaning changes
BUILTIN_FIELDS = frozenset({"builtin_pieces", "merge_fill_m"})  # settings of the built-in objects' pieces, not CoACD's
# Points on a merged piece are sampled this far apart (at scale 1, scaled with the object) to measure its fill.
MERGE_SAMPLE_SPACING_M = 0.002


class DecompositionConfig(Config):
    """How objects become convex collision pieces: CoACD settings for meshes loaded from files, and the
    merging of the built-in objects' convex parts.

    CoACD defaults were chosen by timing CoACD on the 16 K-face YCB mug on one core (docs/scenes.md,
    "Collision models"): CoACD's defaults (threshold 0.05, 20 nodes x 150 iterations, pre-pass 50)
    took 162.3 s for 65 pieces; threshold 0.1 with 15 nodes x 60 iterations and pre-pass 40 took
    37.6 s for 27 pieces, fine enough for objects resting on each other. The pieces are the exact convex
    hulls CoACD finds (its hull decimation is off), so together they cover the mesh.
    """

    # The largest allowed concavity, relative to the mesh's size (CoACD's default 0.05; see above).
    threshold: float = Field(0.1, ge=0.01, le=1.0, description="CoACD concavity threshold (relative)")
    mcts_iterations: int = Field(60, ge=10, le=1000, description="CoACD tree-search iterations per cut (CoACD default 150)")
    mcts_nodes: int = Field(15, ge=5, le=100, description="CoACD tree-search child nodes (CoACD default 20)")
    preprocess_resolution: int = Field(40, ge=20, le=200, description="voxels per side of CoACD's manifold pre-pass (CoACD default 50)")
    max_parts: int = Field(-1, ge=-1, le=512, description="most convex pieces (-1: as many as the threshold needs)")
    seed: int = Field(0, ge=0, description="CoACD's random seed (its search is randomised)")
    # Built-in objects (docs/scenes.md, "Collision models"). "parts": every convex part of the recipe is a piece
    # (the bowl 161, the mug 53, the cup 41: PhysX's step time follows the pieces); "merged-1": neighbouring parts
    # merged by `objects.piece_merge` (version 1 of that algorithm). The name is part of every dataset's layout
    # and of every settled document's parameters, so scenes settled with other pieces are told apart.
    builtin_pieces: Literal["parts", "merged-1"] = Field("merged-1", description="collision pieces of built-in objects: their convex parts, or those merged ('merged-1')")
    # 1 mm: on 20 built-in s1 scenes settling took 0.095 instead of 0.161 s of CPU time per scene with the parts and
    # the piles stood as well when simulated again; 2 mm took 0.086 s but brought 14 instead of 17 piles to rest
    # before the time limit (docs/scenes.md, "Collision models").
    merge_fill_m: float = Field(0.001, ge=0.0, le=0.01, description="a merged piece reaches at most this far outside the object, at scale 1 (scaled with the object), metres")

    def cache_key(self, mesh: trimesh.Trimesh) -> str:
        """sha256 of the mesh content, the CoACD settings and the cache version (the built-in settings play no part)."""
        settings = json.dumps({"version": CACHE_VERSION, **self.model_dump(mode="json", exclude=set(BUILTIN_FIELDS))}, sort_keys=True)
        return hashlib.sha256(mesh_fingerprint(mesh).encode() + settings.encode()).hexdigest()

    def merge_key(self, model: ObjectModel) -> str:
        """sha256 of the model's mesh and convex parts (at its scale) and the merge settings."""
        h = hashlib.sha256(mesh_fingerprint(model.mesh).encode())
        for part in model.convex_parts:
            h.update(np.ascontiguousarray(part.vertices, dtype=np.float64).tobytes())
        settings = {"pieces": self.builtin_pieces, "fill_m": self.merge_fill_m, "spacing_m": MERGE_SAMPLE_SPACING_M, "scale": model.scale}
        h.update(json.dumps(settings, sort_keys=True).encode())
        return h.hexdigest()


def decompose(mesh: trimesh.Trimesh, config: DecompositionConfig) -> tuple[trimesh.Trimesh, ...]:
    """Convex pieces covering `mesh`, by CoACD (no cache; tens of seconds to minutes per mesh).

    Parameters
    ----------
    mesh : watertight mesh, metres, object frame.

    Returns
    -------
    Convex meshes in the same frame and unit, in CoACD's order.
    """
    import coacd

    coacd.set_log_level("error")
    try:
        parts = coacd.run_coacd(
            coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)),
            threshold=config.threshold,
            max_convex_hull=config.max_parts,
            preprocess_mode="auto",
            preprocess_resolution=config.preprocess_resolution,
            mcts_nodes=config.mcts_nodes,
            mcts_iterations=config.mcts_iterations,
            # CoACD's own decimation of each hull cuts into the mesh (17 mm on the YCB cracker box);
            # `enclosing_hull` reduces the pieces outwards instead.
            decimate=False,
            seed=config.seed,
        )
    except Exception as err:  # noqa: BLE001 - CoACD raises plain RuntimeErrors from C++
        raise MeshError(f"convex decomposition failed ({type(err).__name__}: {err})") from None
    pieces = tuple(trimesh.Trimesh(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64), process=False) for v, f in parts)
    pieces = tuple(p for p in pieces if len(p.vertices) >= 4)
    if not pieces:
        raise MeshError("convex decomposition returned no piece with volume")
    return pieces


def cache_path(mesh: trimesh.Trimesh, config: DecompositionConfig, cache_dir: Path) -> Path:
    return Path(cache_dir) / CACHE_FOLDER / f"{config.cache_key(mesh)}.npz"


def load_decomposition(path: Path) -> tuple[trimesh.Trimesh, ...] | None:
    """The pieces stored at `path`, or None when it is missing or unreadable."""
    arrays = load_arrays(path, ("vertices", "faces", "vertex_counts", "face_counts"))
    if arrays is None:
        return None
    v_ends, f_ends = np.cumsum(arrays["vertex_counts"]), np.cumsum(arrays["face_counts"])
    pieces = []
    for v0, v1, f0, f1 in zip(np.r_[0, v_ends[:-1]], v_ends, np.r_[0, f_ends[:-1]], f_ends):
        pieces.append(trimesh.Trimesh(arrays["vertices"][v0:v1], arrays["faces"][f0:f1], process=False))
    return tuple(pieces)


def cached_decomposition(mesh: trimesh.Trimesh, config: DecompositionConfig, cache_dir: Path) -> tuple[tuple[trimesh.Trimesh, ...], bool]:
    """(pieces, computed): the collision pieces of `mesh` from the cache, computed and stored if missing.

    The pieces are CoACD's, each passed through `enclosing_hull` (at most `PHYSX_MAX_HULL_VERTICES`
    vertices, containing the CoACD piece), as convex meshes. The entry is written atomically, so parallel
    workers may race on one mesh without harm (each computes the same pieces; the last rename wins).
    """
    path = cache_path(mesh, config, cache_dir)
    pieces = load_decomposition(path)
    if pieces is not None:
        return pieces, False
    pieces = tuple(trimesh.convex.convex_hull(enclosing_hull(p.vertices)) for p in decompose(mesh, config))
    save_arrays(
        path,
        vertices=np.concatenate([p.vertices for p in pieces]),
        faces=np.concatenate([p.faces for p in pieces]),
        vertex_counts=np.array([len(p.vertices) for p in pieces], dtype=np.int64),
        face_counts=np.array([len(p.faces) for p in pieces], dtype=np.int64),
    )
    return pieces, True


def import_sapien():
    """The `sapien` module, imported without its warning about a missing system Vulkan library (used by
    its renderer; physics needs none)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Failed to find system libvulkan", category=UserWarning)
        import sapien
    return sapien


def physx_shapes(parts: tuple[np.ndarray, ...], material, *, contact_offset_m: float, rest_offset_m: float) -> list:
    """SAPIEN PhysX convex shapes of `parts` (from `collision_parts`), one per piece, in the body frame."""
    physx = import_sapien().physx

    shapes = []
    for vertices in parts:
        shape = physx.PhysxCollisionShapeConvexMesh(np.asarray(vertices, dtype=np.float32), np.ones(3, dtype=np.float32), material)
        shape.contact_offset = contact_offset_m
        shape.rest_offset = rest_offset_m
        shapes.append(shape)
    return shapes


def collision_parts(object_set, model: ObjectModel, config: DecompositionConfig) -> tuple[np.ndarray, ...]:
    """The convex pieces `model` is simulated with: (V_i, 3) float64 vertices, metres, object frame.

    Built-in objects give their own convex parts (``config.builtin_pieces == "parts"``) or those merged into
    fewer pieces that reach at most ``config.merge_fill_m * model.scale`` outside the object (`builtin_pieces`).
    Others are decomposed at scale 1 (the model of the
    same source loaded at scale 1 from `object_set`), from the cache under ``object_set.cache_dir``
    when present, and scaled by ``model.scale``. A missing decomposition is computed here (logged);
    ``biggrasp objects prepare`` fills the cache beforehand. Every piece has been passed through
    `enclosing_hull` (the cached ones before they were stored), so it has at most
    `PHYSX_MAX_HULL_VERTICES` vertices and contains its part.
    """
    if model.convex_parts:
        return builtin_pieces(model, config, object_set.cache_dir)
    unit = object_set.load(model.source, 1.0)
    path = cache_path(unit.mesh, config, object_set.cache_dir)
    pieces = load_decomposition(path)
    if pieces is None:
        log.warning("%s: no convex decomposition cached; computing it now (about a minute; 'biggrasp objects prepare' does it beforehand)", model.name)
        try:
            pieces, _ = cached_decomposition(unit.mesh, config, object_set.cache_dir)
        except MeshError as err:
            raise MeshError(f"{model.source.key}: {err}") from None
    return tuple(np.asarray(p.vertices, dtype=np.float64) * model.scale for p in pieces)


def builtin_pieces(model: ObjectModel, config: DecompositionConfig, cache_dir: Path | None) -> tuple[np.ndarray, ...]:
    """The collision pieces of a built-in object (one with `convex_parts`): (V_i, 3) float64, metres, object frame.

    "parts": each part through `enclosing_hull`. "merged-1": `piece_merge.merge_convex_parts` of the parts with
    fill ``merge_fill_m * scale`` and sample spacing ``MERGE_SAMPLE_SPACING_M * scale`` (the same pieces at every
    scale), cached under `cache_dir` (None: not cached) by `DecompositionConfig.merge_key`; a second or so per
    object with many parts (the bowl) the first time.
    """
    if config.builtin_pieces == "parts" or len(model.convex_parts) == 1:
        return tuple(enclosing_hull(p.vertices) for p in model.convex_parts)
    from biggrasp.objects.piece_merge import merge_convex_parts

    path = None if cache_dir is None else Path(cache_dir) / CACHE_FOLDER / f"merged-{config.merge_key(model)}.npz"
    if path is not None:
        arrays = load_arrays(path, ("vertices", "vertex_counts"))
        if arrays is not None:
            return tuple(np.split(arrays["vertices"], np.cumsum(arrays["vertex_counts"])[:-1]))
    pieces = merge_convex_parts([p.vertices for p in model.convex_parts], config.merge_fill_m * model.scale, MERGE_SAMPLE_SPACING_M * model.scale)
    if path is not None:
        save_arrays(path, vertices=np.concatenate(pieces), vertex_counts=np.array([len(p) for p in pieces], dtype=np.int64))
    return pieces


def missing_decompositions(object_set, config: DecompositionConfig, models=None) -> list[str]:
    """Names of the objects of `object_set` (or of `models`, objects of that set, e.g. a scene's) whose convex
    decomposition is not in the set's cache (none for built-ins, whose convex pieces come with them)."""
    missing = []
    # decompositions are cached at scale 1 (`collision_parts`), whatever the scale an object is used at
    units = (object_set.model(key, 1.0) for key in object_set.keys()) if models is None else (object_set.load(m.source, 1.0) for m in models)
    for model in units:
        if not model.convex_parts and model.name not in missing and not cache_path(model.mesh, config, object_set.cache_dir).is_file():
            missing.append(model.name)
    return missing
