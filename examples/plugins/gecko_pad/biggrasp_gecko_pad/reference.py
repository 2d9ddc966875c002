"""The kernel in plain NumPy, the same float32 operations in the same order (for the tests)."""

import numpy as np

from biggrasp.grasps import frame_arrays
from biggrasp.render.lines import line_surface_reference

from biggrasp_gecko_pad.kernel import PadContacts, grid

F32 = np.float32


def evaluate_pads_reference(field, points, rotation, spec) -> PadContacts:
    p, x, y, a = frame_arrays(points, rotation)
    search = (F32(spec.line_step_m), spec.line_steps, spec.line_steps, spec.line_bisections)
    _, target, found = line_surface_reference(field, p, a, *search)
    target = np.where(found, target, -1).astype(np.int32)
    offsets = grid(spec.side_m, spec.samples)
    lines = [line_surface_reference(field, (p + u * x + v * y).astype(F32), a, *search) for u in offsets for v in offsets]
    top = np.full(len(p), F32(-1.0e6), F32)
    for t, _, ok in lines:
        top = np.where(ok, np.maximum(top, t), top)
    touching = np.zeros(len(p), np.int64)
    for t, o, ok in lines:
        touching += ok & (o == target) & (target >= 1) & (t >= top - F32(spec.conform_m))
    fraction = (touching.astype(F32) / F32(spec.samples * spec.samples)).astype(F32)
    return PadContacts(target=target, fraction=fraction, rest_m=top)
