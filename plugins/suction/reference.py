"""Plain NumPy reference of the suction cup's seal (docs/grippers/suction.md), used only by the tests.

Every float32 operation is the kernel's, in the kernel's order, vectorised over grasps, so both make the
same decisions at every threshold.
"""

from __future__ import annotations

import numpy as np

from biggrasp.grasps import frame_arrays
from biggrasp.plugins.suction.kernel import CupSeals
from biggrasp.plugins.suction.rules import COLLISION, HOLE, MAX_STRAIN, NO_TARGET, RING_OFF_TARGET, STRAIN, ring_directions
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.render.heightfield import HeightField
from biggrasp.render.lines import line_surface_reference

_F32 = np.float32


def _strain(d: np.ndarray, rest: np.float32) -> np.ndarray:
    """|l - l0| / l0 of springs with end-to-end vectors d (G, 3)."""
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    return (np.abs(length - rest) / rest).astype(_F32)


def evaluate_cups_reference(heightfield: HeightField, points: np.ndarray, rotation: np.ndarray, spec: SuctionSpec) -> CupSeals:
    """`kernel.evaluate_cups` in NumPy."""
    p, x, y, a = frame_arrays(points, rotation)
    g = len(p)
    dt, steps, bis = _F32(spec.line_step_m), spec.line_steps, spec.line_bisections
    radius, height = _F32(spec.cup_radius_m), _F32(spec.cone_height_m)
    t0, o0, found0 = line_surface_reference(heightfield, p, a, dt, steps, steps, bis)
    c = (p + t0[:, None] * a).astype(_F32)
    target = np.where(found0, o0, -1).astype(np.int32)
    failure = np.where(target < 1, NO_TARGET, 0).astype(np.int32)
    n = spec.perimeter_vertices
    dirs = ring_directions(n)
    ring = np.zeros((n, g, 3), _F32)
    for i in range(n):
        q = (c + radius * (dirs[i, 0] * x + dirs[i, 1] * y)).astype(_F32)
        ti, oi, fi = line_surface_reference(heightfield, q, a, dt, steps, steps, bis)
        ring[i] = q + ti[:, None] * a
        failure |= np.where(~fi | (oi != target), RING_OFF_TARGET, 0).astype(np.int32)
    apex = (c + height * a).astype(_F32)
    worst = np.zeros(g, _F32)
    rests = (_F32(spec.perimeter_rest_m), _F32(spec.flexion_rest_m), _F32(spec.cone_rest_m))
    for i in range(n):
        j, k = (i + 1) % n, (i + 2) % n
        worst = np.maximum(worst, _strain(ring[j] - ring[i], rests[0]))
        worst = np.maximum(worst, _strain(ring[k] - ring[i], rests[1]))
        worst = np.maximum(worst, _strain(ring[i] - apex, rests[2]))
    failure |= np.where(worst > _F32(spec.strain_limit), STRAIN, 0).astype(np.int32)
    clearance, hole_depth = _F32(spec.collision_clearance_m), _F32(spec.hole_depth_m)
    for i in range(n):
        j = (i + 1) % n
        for end in (ring[i], ((ring[i] + ring[j]) * _F32(0.5)).astype(_F32)):
            for s in range(1, spec.cone_samples + 1):
                lam = _F32(s) / _F32(spec.cone_samples + 1)
                point = (apex + lam * (end - apex)).astype(_F32)
                h, _ = heightfield.sample(point[:, :2])
                failure |= np.where(point[:, 2] < h - clearance, COLLISION, 0).astype(np.int32)
    for i in range(n):
        for s in range(1, spec.interior_samples + 1):
            lam = _F32(s) / _F32(spec.interior_samples + 1)
            point = (c + lam * (ring[i] - c)).astype(_F32)
            h, o = heightfield.sample(point[:, :2])
            failure |= np.where((h < point[:, 2] - hole_depth) | (o != target), HOLE, 0).astype(np.int32)
    return CupSeals(sealed=failure == 0, target=target, centre=c, strain=np.minimum(worst, _F32(MAX_STRAIN)), failure=failure)
