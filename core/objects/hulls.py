"""Convex hulls with few vertices that still contain a point set (PhysX cooks at most 255 polygons per hull)."""

from __future__ import annotations

import numpy as np

# PhysX cooks a convex hull of at most 255 polygons, dropping vertices beyond that, which shrinks a
# finely tessellated piece inwards (0.67 mm under the built-in ball's 642 vertices). Pieces are therefore
# reduced here, outwards, to at most this many vertices. PhysX also merges vertices within its plane
# tolerance (0.7 mm at SAPIEN's 1 m tolerance scale) of a face, which can shrink a piece by up to that;
# cooking at a larger scale avoids it but made resting piles jitter, so it is left as it is (docs/scenes.md).
PHYSX_MAX_HULL_VERTICES = 120


def enclosing_hull(vertices: np.ndarray, max_vertices: int = PHYSX_MAX_HULL_VERTICES) -> np.ndarray:
    """At most `max_vertices` points whose convex hull contains every point of `vertices`.

    The hull's own vertices when there are few enough. Otherwise two subsets of them are tried, each then
    scaled about its mean just enough to contain every input point, and the one of smaller volume is
    kept: a farthest-point subset (even spread: best on round pieces) and a greedy one that starts from
    the six extreme points and adds, a few at a time, the points farthest outside its hull (best on
    boxes and flat faces). The result is at most a little larger than the input hull, never smaller.

    Parameters
    ----------
    vertices : (V, 3) float64 points, metres.

    Returns
    -------
    (K, 3) float64, K <= max_vertices.
    """
    from scipy.spatial import ConvexHull

    points = np.asarray(vertices, dtype=np.float64)
    corners = points[ConvexHull(points).vertices]
    if len(corners) <= max_vertices:
        return corners
    best, best_volume = None, np.inf
    for subset in (_farthest_points(corners, max_vertices), _outermost_points(corners, max_vertices)):
        grown = _grown_to_contain(subset, corners)
        volume = ConvexHull(grown).volume
        if volume < best_volume:
            best, best_volume = grown, volume
    return best


def _farthest_points(corners: np.ndarray, count: int) -> np.ndarray:
    """Farthest-point sampling: first the point farthest from the mean, then always the farthest from those chosen."""
    centre = corners.mean(axis=0)
    chosen = [int(np.argmax(np.linalg.norm(corners - centre, axis=1)))]
    nearest = np.linalg.norm(corners - corners[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, np.linalg.norm(corners - corners[chosen[-1]], axis=1))
    return corners[np.sort(chosen)]


def _outermost_points(corners: np.ndarray, count: int, batch: int = 8) -> np.ndarray:
    """Greedy: the six extreme points, then repeatedly the `batch` points farthest outside the chosen ones' hull."""
    from scipy.spatial import ConvexHull

    chosen = sorted({int(i) for axis in range(3) for i in (np.argmin(corners[:, axis]), np.argmax(corners[:, axis]))})
    while len(chosen) < count:
        try:
            planes = ConvexHull(corners[chosen]).equations
        except Exception:  # noqa: BLE001 - Qhull refuses flat starts; spread out by farthest points instead
            return _farthest_points(corners, count)
        excess = (corners @ planes[:, :3].T + planes[:, 3]).max(axis=1)
        outside = [int(i) for i in np.argsort(-excess, kind="stable")[: min(batch, count - len(chosen))] if excess[i] > 0.0]
        if not outside:
            break
        chosen = sorted(set(chosen) | set(outside))
    return corners[chosen]


def _grown_to_contain(subset: np.ndarray, points: np.ndarray) -> np.ndarray:
    """`subset` scaled about its mean by the least factor >= 1 whose hull contains every one of `points`."""
    from scipy.spatial import ConvexHull

    centre = subset.mean(axis=0)
    planes = ConvexHull(subset).equations  # n . x + d <= 0 inside, |n| = 1
    reach = -(planes[:, :3] @ centre + planes[:, 3])  # distance of each face from the centre, > 0
    factor = max(1.0, float(((points - centre) @ planes[:, :3].T / reach).max()))
    return centre + factor * (subset - centre)
