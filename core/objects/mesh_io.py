"""Loading object meshes from files, with checks that name the file and the problem."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import trimesh

from biggrasp.errors import MeshError

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MIN_EXTENT_M = 0.003  # smaller than any graspable household object: probably wrong units
MAX_EXTENT_M = 1.0  # larger than the 0.70 m table: probably millimetres read as metres


def load_mesh(path: str | Path, *, repair: bool = True) -> trimesh.Trimesh:
    """Load a watertight mesh in metres from an OBJ, STL or PLY file.

    Refused, with `MeshError` naming the file and the reason: a missing or unparsable file, no faces,
    non-finite vertices, a largest extent outside [3 mm, 1 m] (wrong units), or a surface that is
    not watertight (open edges) or not manifold (edges shared by more than two triangles). With ``repair=True`` small holes are filled and inverted winding is flipped
    first; every repair is logged at WARNING level.

    Returns
    -------
    trimesh.Trimesh in the file's frame, metres, with outward winding (positive volume).
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} (use {', '.join(MESH_SUFFIXES)})")
    if path.stat().st_size == 0:
        raise MeshError(f"{path}: contains no triangles: the file is empty (0 bytes)")
    try:
        raw = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - trimesh raises many types for malformed files
        raise MeshError(f"{path}: cannot be parsed as {path.suffix[1:].upper()} ({type(err).__name__}: {err})") from None
    if not isinstance(raw, trimesh.Trimesh) or len(raw.faces) == 0 or len(raw.vertices) == 0:
        raise MeshError(f"{path}: contains no triangles{_why_no_triangles(path)}")
    if not np.isfinite(raw.vertices).all():
        bad = int((~np.isfinite(raw.vertices)).any(axis=1).sum())
        raise MeshError(f"{path}: {bad} vertices are NaN or infinite")
    # The extent is checked on the file's own vertices, before trimesh merges them: merging rounds coordinates
    # to integers of 1e-8 m, which overflows for absurd sizes and would collapse every triangle.
    faces = np.asarray(raw.faces)
    if faces.min() < 0 or faces.max() >= len(raw.vertices):
        raise MeshError(f"{path}: faces refer to vertices the file does not have ({len(raw.vertices)} vertices)")
    used = np.asarray(raw.vertices, dtype=np.float64)[np.unique(faces)]
    extent = float((used.max(axis=0) - used.min(axis=0)).max())
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise MeshError(
            f"{path}: largest extent {extent:.4g} m is outside [{MIN_EXTENT_M}, {MAX_EXTENT_M}] m; "
            "meshes must be in metres"
        )
    mesh = trimesh.Trimesh(vertices=raw.vertices, faces=raw.faces, process=True)
    if len(mesh.faces) == 0 or not (mesh.area_faces > 0).any():
        raise MeshError(f"{path}: all triangles are degenerate (zero area)")
    if not mesh.is_watertight and repair:
        open_edges = _open_edge_count(mesh)
        trimesh.repair.fill_holes(mesh)
        if mesh.is_watertight:
            log.warning("%s: repaired: filled holes bounded by %d open edges", path, open_edges)
    if not mesh.is_watertight:
        open_edges, shared_edges = _edge_use_counts(mesh)
        if shared_edges:
            raise MeshError(
                f"{path}: not a closed manifold surface: {_edges(shared_edges)} shared by more than two triangles"
                f"{f' and {_edges(open_edges)} open' if open_edges else ''}; its volume and mass centre would be wrong"
            )
        raise MeshError(
            f"{path}: not watertight ({open_edges} open edges){' after hole filling' if repair else ''}; "
            "its volume and mass centre would be wrong"
        )
    if not mesh.is_winding_consistent:
        if not repair:
            raise MeshError(f"{path}: inconsistent face winding")
        trimesh.repair.fix_winding(mesh)
        log.warning("%s: repaired: made face winding consistent", path)
    if mesh.volume < 0:
        if not repair:
            raise MeshError(f"{path}: faces point inwards (negative volume)")
        mesh.invert()
        log.warning("%s: repaired: faces pointed inwards, inverted", path)
    if not mesh.volume > 0:
        raise MeshError(f"{path}: encloses no volume")
    return mesh


STL_HEADER_BYTES, STL_TRIANGLE_BYTES = 84, 50  # binary STL: 80-byte header, uint32 count; 50 bytes a triangle


def _why_no_triangles(path: Path) -> str:
    """Why a (non-empty) file trimesh read no triangles from holds none, as ": reason", where the bytes tell: an
    STL that is neither ASCII nor a binary STL of its own size (cut short, or not an STL at all: trimesh then
    falls back to reading it as ASCII and finds nothing), or an ASCII STL without its end. "" otherwise."""
    size = path.stat().st_size
    if path.suffix.lower() != ".stl":
        return ""
    with open(path, "rb") as f:
        head = f.read(STL_HEADER_BYTES)
        f.seek(max(0, size - 256))
        tail = f.read()
    if head.lstrip().lower().startswith(b"solid"):
        if b"endsolid" not in tail.lower():
            return ": an ASCII STL without its closing 'endsolid' line (cut short)"
        return ""  # ASCII STL (or a binary one whose header starts so) with no facet trimesh could read
    if size < STL_HEADER_BYTES:
        return f": {size} bytes, shorter than a binary STL's {STL_HEADER_BYTES}-byte header, and no ASCII STL ('solid' line)"
    count = int(np.frombuffer(head[80:84], dtype="<u4")[0])
    expected = STL_HEADER_BYTES + STL_TRIANGLE_BYTES * count
    if expected != size:
        state = "cut short" if expected > size else "longer than its triangles"
        return (f": its binary STL header declares {count:,} triangles ({expected:,} bytes) but the file has {size:,} bytes "
                f"({state}, or not an STL file)")
    return ""


def _edges(n: int) -> str:
    return f"{n} edge is" if n == 1 else f"{n} edges are"


def _edge_use_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(edges used by exactly one face, edges used by more than two faces): open and non-manifold edges."""
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def _open_edge_count(mesh: trimesh.Trimesh) -> int:
    """Number of edges used by exactly one face."""
    return _edge_use_counts(mesh)[0]
