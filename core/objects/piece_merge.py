"""Fewer collision pieces: neighbouring convex parts merged while the merged piece stays close to the object.

A built-in object is the union of its convex parts (`objects.shapes`): thin walls of open containers are
rings of many narrow segments (the bowl 161 parts, the mug 53, the cup 41), curved bodies chains of hulls.
PhysX's step time grows with the number of convex shapes near each other, and most of those segments are
needed only for the rendered mesh, not for a pile that stands. `merge_convex_parts` replaces two touching
pieces by the convex hull of both whenever that hull reaches at most `max_fill_m` outside the object
(into a concavity: the inside of a wall's curve, the crease between a handle and its mug), cheapest merge
first (greedy, like the merging step of hierarchical approximate convex decompositions), until no merge
is cheap enough. Every piece contains the parts it was made of, so together the pieces still cover the
object; a piece is at most `max_fill_m` thicker than the object anywhere (up to the sampling below).

How far a merged hull reaches outside: points on the faces of the hull that are not faces of the two
pieces (the new faces bridge the concavity) are sampled on a barycentric grid of about
`sample_spacing_m`, plus each face's centroid and edge midpoints, and for each point the signed distance
to every nearby part is bounded by its face planes (``max_j n_j . x + d_j``, exact over a face, a lower
bound near an edge); a point's fill is its smallest bound over the parts, the hull's fill the largest over
its points and over the fills of the two pieces. Merged hulls with more than `PHYSX_MAX_HULL_VERTICES`
vertices are reduced by `enclosing_hull` (which grows them slightly) and then measured over every face.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

import numpy as np

from biggrasp.objects.hulls import PHYSX_MAX_HULL_VERTICES, enclosing_hull

TOUCH_M = 1.0e-6  # parts closer than this touch (parts of a ring share their faces exactly)
_ON_FACE_M = 1.0e-9  # a hull face centroid this close to a piece's boundary lies on that piece's face
_MAX_GRID = 12  # at most this many grid steps along a face's longest edge


class _Object:
    """The object as its convex parts: face planes (n, d) with |n| = 1, n . x + d <= 0 inside, and boxes."""

    def __init__(self, parts: Sequence[np.ndarray]) -> None:
        from scipy.spatial import ConvexHull

        self.planes = [ConvexHull(p).equations for p in parts]
        self.flat = np.vstack(self.planes)
        self.owner = np.concatenate([np.full(len(e), i) for i, e in enumerate(self.planes)])
        self.counts = np.array([len(e) for e in self.planes])
        self.lo = np.array([p.min(axis=0) for p in parts])
        self.hi = np.array([p.max(axis=0) for p in parts])

    def fill(self, points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        """How far the farthest of `points` (K, 3), all inside the box [lo, hi], lies outside every part (>= 0)."""
        near = np.flatnonzero(np.all(self.lo <= hi, axis=1) & np.all(lo <= self.hi, axis=1))
        planes = self.flat[np.isin(self.owner, near)]
        starts = np.r_[0, np.cumsum(self.counts[near])[:-1]]
        signed = points @ planes[:, :3].T + planes[:, 3]
        return float(max(0.0, np.maximum.reduceat(signed, starts, axis=1).min(axis=1).max()))

    def touch(self, i: int, j: int, parts: Sequence[np.ndarray]) -> bool:
        """Parts i and j overlap or touch: a vertex of one lies in (or within TOUCH_M of) the other."""
        if not (np.all(self.lo[i] - TOUCH_M <= self.hi[j]) and np.all(self.lo[j] - TOUCH_M <= self.hi[i])):
            return False
        pi, pj = self.planes[i], self.planes[j]
        j_in_i = (parts[j] @ pi[:, :3].T + pi[:, 3]).max(axis=1).min()
        i_in_j = (parts[i] @ pj[:, :3].T + pj[:, 3]).max(axis=1).min()
        return bool(min(j_in_i, i_in_j) <= TOUCH_M)


class _Piece:
    """A collision piece: hull vertices (V, 3), face planes, box and its fill (how far it reaches outside)."""

    def __init__(self, vertices: np.ndarray, fill: float) -> None:
        from scipy.spatial import ConvexHull

        hull = ConvexHull(vertices)
        self.vertices = hull.points[hull.vertices]
        self.planes = hull.equations
        self.fill = fill
        self.lo, self.hi = self.vertices.min(axis=0), self.vertices.max(axis=0)


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric coordinates (u, w) of a triangle grid with n steps per edge, ((n + 1)(n + 2) / 2,) each."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    inside = (i + j) <= n
    return i[inside] / n, j[inside] / n


def _face_samples(triangles: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points on triangles (T, 3, 3) at most about `spacing_m` apart along their edges, (K, 3)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    edge = np.maximum(np.maximum(np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)), np.linalg.norm(a - c, axis=1))
    steps = np.clip(np.ceil(edge / spacing_m), 1, _MAX_GRID).astype(int)
    out = []
    for n in np.unique(steps):
        k = steps == n
        u, w = _grid(int(n))
        out.append((a[k][:, None] + u[None, :, None] * (b - a)[k][:, None] + w[None, :, None] * (c - a)[k][:, None]).reshape(-1, 3))
    return np.vstack(out)


def _merge_cost(obj: _Object, pa: _Piece, pb: _Piece, max_fill_m: float, spacing_m: float) -> tuple[float, np.ndarray]:
    """(fill of the merged hull of pieces a and b, its vertices); the fill is only a lower bound (above
    `max_fill_m`) when the coarse samples already exceed `max_fill_m`."""
    from scipy.spatial import ConvexHull

    points = np.vstack([pa.vertices, pb.vertices])
    hull = ConvexHull(points)
    reduced = len(hull.vertices) > PHYSX_MAX_HULL_VERTICES
    if reduced:
        hull = ConvexHull(enclosing_hull(points))
    triangles = hull.points[hull.simplices]
    centroids = triangles.mean(axis=1)
    vertices = hull.points[hull.vertices]
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    base = max(pa.fill, pb.fill)
    if reduced:
        new = np.ones(len(triangles), dtype=bool)  # grown: every face may have moved outwards
    else:
        na = len(pa.vertices)
        on_a = np.all(hull.simplices < na, axis=1) & ((centroids @ pa.planes[:, :3].T + pa.planes[:, 3]).max(axis=1) > -_ON_FACE_M)
        on_b = np.all(hull.simplices >= na, axis=1) & ((centroids @ pb.planes[:, :3].T + pb.planes[:, 3]).max(axis=1) > -_ON_FACE_M)
        new = ~(on_a | on_b)
    if not new.any():
        return base, vertices
    t = triangles[new]
    coarse = np.vstack([centroids[new], 0.5 * (t[:, 0] + t[:, 1]), 0.5 * (t[:, 1] + t[:, 2]), 0.5 * (t[:, 2] + t[:, 0])])
    fill = obj.fill(coarse, lo, hi)
    if fill > max_fill_m:
        return fill, vertices
    return max(base, fill, obj.fill(_face_samples(t, spacing_m), lo, hi)), vertices


def merge_convex_parts(parts: Sequence[np.ndarray], max_fill_m: float, sample_spacing_m: float) -> tuple[np.ndarray, ...]:
    """Convex pieces covering the union of convex `parts`, fewer where merging costs little.

    Parameters
    ----------
    parts : convex parts, each (V_i, 3) float64 points in metres (their hull is the part), one object frame;
        together they are the object.
    max_fill_m : the farthest a merged piece may reach outside the object, metres; 0 merges only pieces
        whose hull adds nothing.
    sample_spacing_m : spacing of the points at which that is measured, metres.

    Returns
    -------
    Convex pieces, each (K_j, 3) float64 hull vertices (K_j <= `PHYSX_MAX_HULL_VERTICES` for merged pieces;
    an unmerged part is returned as `enclosing_hull` of it), in the order they were formed (unmerged parts
    first, in input order). Deterministic: the same parts give the same pieces.
    """
    if not (max_fill_m >= 0.0 and math.isfinite(max_fill_m)):
        raise ValueError(f"max_fill_m must be finite and >= 0, got {max_fill_m}")
    if not sample_spacing_m > 0.0:
        raise ValueError(f"sample_spacing_m must be > 0, got {sample_spacing_m}")
    parts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in parts]
    if len(parts) < 2:
        return tuple(enclosing_hull(p) for p in parts)
    obj = _Object(parts)
    pieces = {i: _Piece(enclosing_hull(p), 0.0) for i, p in enumerate(parts)}
    neighbours: dict[int, set[int]] = {i: set() for i in pieces}
    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            if obj.touch(i, j, parts):
                neighbours[i].add(j)
                neighbours[j].add(i)
    heap: list[tuple[float, int, int, np.ndarray]] = []

    def consider(a: int, b: int) -> None:
        cost, vertices = _merge_cost(obj, pieces[a], pieces[b], max_fill_m, sample_spacing_m)
        if cost <= max_fill_m:
            heapq.heappush(heap, (cost, a, b, vertices))

    for a in sorted(neighbours):
        for b in sorted(neighbours[a]):
            if a < b:
                consider(a, b)
    new_id = len(parts)
    while heap:
        cost, a, b, vertices = heapq.heappop(heap)
        if a not in pieces or b not in pieces:
            continue  # one of them was merged already
        del pieces[a], pieces[b]
        pieces[new_id] = _Piece(vertices, cost)
        neighbours[new_id] = (neighbours.pop(a) | neighbours.pop(b)) - {a, b}
        for k in neighbours[new_id]:
            neighbours[k] -= {a, b}
            neighbours[k].add(new_id)
        for k in sorted(neighbours[new_id]):
            consider(k, new_id)
        new_id += 1
    return tuple(pieces[k].vertices for k in sorted(pieces))
