"""Plain NumPy reference of the parallel jaw's grasps (docs/grippers/jaw.md), used only by the tests.

Every float32 operation is the kernel's, in the kernel's order, vectorised over grasps (lanes that the
kernel would have left keep their values), so both make the same decisions at every threshold.

`label_reference` is the labelling as it was before the wrench resistance of every yaw moved onto the
kernel's device (`quality.py`): `GraspResults` of every yaw, then `biggrasp.quality.wrench_resistance` on them
in NumPy; the tests and benchmarks/bench_grippers.py compare the label maps of both.
"""

from __future__ import annotations

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, frame_arrays
from biggrasp.plugins.jaw.kernel import JawGrasps, sample_tables
from biggrasp.plugins.jaw.rules import FINGERS_BLOCKED, NO_CONTACT, NO_TARGET, NOT_ANTIPODAL, NOT_FOUND_M, OTHER_OBJECT, PALM, STEEP, yaw_angles
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.render.heightfield import HeightField
from biggrasp.render.lines import line_surface_reference

_F32 = np.float32


class _Frames:
    def __init__(self, field: HeightField, spec: JawSpec, o, x, y, a) -> None:
        self.field, self.o, self.x, self.y, self.a = field, o, x, y, a
        self.dt, self.steps, self.bis = _F32(spec.line_step_m), spec.line_steps, spec.line_bisections

    def height(self, lanes: np.ndarray, u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`kernel._height` for the grasps `lanes`, at (u, w) (each (L,) float32)."""
        q = (self.o[lanes] + u[:, None] * self.x[lanes] + w[:, None] * self.y[lanes]).astype(_F32)
        t, own, found = line_surface_reference(self.field, q, self.a[lanes], self.dt, self.steps, self.steps, self.bis)
        return np.where(found, t, _F32(NOT_FOUND_M)).astype(_F32), np.where(found, own, -1).astype(np.int32)


def _close(fr: _Frames, spec: JawSpec, lanes: np.ndarray, sigma: np.float32, w: np.ndarray, level: np.ndarray):
    """`kernel._close` for the grasps `lanes`: contact distance, owner, hit."""
    half, step = _F32(0.5 * spec.max_opening_m), _F32(spec.close_step_m)
    m = len(lanes)
    prev = np.full(m, half, _F32)
    contact = np.zeros(m, _F32)
    owner = np.full(m, -1, np.int32)
    hit = np.zeros(m, bool)
    active = np.ones(m, bool)
    for k in range(1, spec.close_steps + 1):
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        u = np.maximum(half - _F32(k) * step, _F32(0)).astype(_F32)
        uu = np.full(len(idx), u, _F32)
        h, own = fr.height(lanes[idx], sigma * uu, w[idx])
        blocked_now = h > level[idx]
        if blocked_now.any():
            b_idx = idx[blocked_now]
            blocked = uu[blocked_now].copy()
            clear = prev[b_idx].copy()
            o_b = own[blocked_now].copy()
            for _ in range(spec.close_bisections):
                mid = ((blocked + clear) * _F32(0.5)).astype(_F32)
                hm, om = fr.height(lanes[b_idx], sigma * mid, w[b_idx])
                inside = hm > level[b_idx]
                blocked = np.where(inside, mid, blocked)
                o_b = np.where(inside, om, o_b)
                clear = np.where(inside, clear, mid)
            contact[b_idx] = ((blocked + clear) * _F32(0.5)).astype(_F32)
            owner[b_idx] = o_b
            hit[b_idx] = True
            active[b_idx] = False
        prev[idx[~blocked_now]] = u
    return contact, owner, hit


def _edge_turn(reach: np.ndarray, owner: np.ndarray, width_w: np.ndarray, jb: np.ndarray, ob: np.ndarray) -> np.ndarray:
    """`kernel._edge_turn` for M grasps: reach and owner (J, M), jb and ob (M,), float32 (M,)."""
    nw, m = reach.shape
    cols = np.arange(m)
    k = np.where(jb == 0, 1, np.where(jb == nw - 1, nw - 2, -1))
    kk = np.maximum(k, 0)
    jj = np.maximum(jb, 0)
    usable = (k >= 0) & (reach[kk, cols] >= _F32(0.0)) & (owner[kk, cols] == ob)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = ((reach[jj, cols] - reach[kk, cols]) / (width_w[jj] - width_w[kk])).astype(_F32)
    return np.where(usable, slope, _F32(0.0)).astype(_F32)


def evaluate_jaws_reference(heightfield: HeightField, points: np.ndarray, rotation: np.ndarray, spec: JawSpec) -> JawGrasps:
    """`kernel.evaluate_jaws` in NumPy."""
    p, x, y, a = frame_arrays(points, rotation)
    g = len(p)
    t0, o0, found0 = line_surface_reference(heightfield, p, a, _F32(spec.line_step_m), spec.line_steps, spec.line_steps, spec.line_bisections)
    o = (p + t0[:, None] * a).astype(_F32)
    target = np.where(found0, o0, -1).astype(np.int32)
    failure = np.where(target < 1, NO_TARGET, 0).astype(np.int32)
    fr = _Frames(heightfield, spec, o, x, y, a)
    width_w, foot_u, palm_u = sample_tables(spec)
    everyone = np.arange(g)
    under = np.full(g, _F32(NOT_FOUND_M), _F32)
    for sigma in (_F32(1.0), _F32(-1.0)):
        for s in foot_u:
            for w in width_w:
                h, _ = fr.height(everyone, np.full(g, sigma * s, _F32), np.full(g, w, _F32))
                under = np.maximum(under, h)
    tip = np.maximum(-_F32(spec.grasp_depth_m), under + _F32(spec.clearance_m)).astype(_F32)
    failure |= np.where(tip > -_F32(spec.min_depth_m), FINGERS_BLOCKED, 0).astype(np.int32)
    width = np.zeros(g, _F32)
    antipodal = np.zeros(g, _F32)
    offset = np.zeros(g, _F32)
    centre = o.copy()
    lanes = np.nonzero(failure == 0)[0]
    if len(lanes):
        m = len(lanes)
        top = (tip[lanes] + _F32(spec.finger_depth_m)).astype(_F32)
        fail = failure[lanes].copy()
        for u in palm_u:
            for w in width_w:
                h, _ = fr.height(lanes, np.full(m, u, _F32), np.full(m, w, _F32))
                fail |= np.where(h > top, PALM, 0).astype(np.int32)
        found = {}
        both = np.ones(m, bool)
        for side, sigma in enumerate((_F32(1.0), _F32(-1.0))):
            best = np.full(m, _F32(-1.0), _F32)
            jb = np.full(m, -1, np.int64)
            ob = np.full(m, -1, np.int32)
            reach = np.full((len(width_w), m), _F32(-1.0), _F32)
            owner = np.full((len(width_w), m), -1, np.int32)
            for j, w in enumerate(width_w):
                uc, oc, hit = _close(fr, spec, lanes, sigma, np.full(m, w, _F32), tip[lanes])
                reach[j] = np.where(hit, uc, _F32(-1.0))
                owner[j] = oc
                better = hit & (uc > best)
                best = np.where(better, uc, best)
                jb = np.where(better, j, jb)
                ob = np.where(better, oc, ob)
            none = jb < 0
            fail |= np.where(none, NO_CONTACT, 0).astype(np.int32)
            both &= ~none
            near = reach >= (best - _F32(spec.contact_tolerance_m))[None, :]
            total = np.zeros(m, _F32)
            count = np.zeros(m, _F32)
            for j, w in enumerate(width_w):
                total = np.where(near[j], (total + w).astype(_F32), total)
                count = np.where(near[j], (count + _F32(1.0)).astype(_F32), count)
            with np.errstate(divide="ignore", invalid="ignore"):
                wb = np.where(none, _F32(0.0), total / count).astype(_F32)
            w_first = width_w[np.maximum(jb, 0)].astype(_F32)
            fail |= np.where(~none & (ob != target[lanes]), OTHER_OBJECT, 0).astype(np.int32)
            ratio = np.full(m, _F32(STEEP), _F32)
            some = np.nonzero(~none)[0]
            if len(some):
                level = (tip[lanes][some] + _F32(spec.slope_rise_m)).astype(_F32)
                u2, _, hit2 = _close(fr, spec, lanes[some], sigma, w_first[some], level)
                r = np.maximum((best[some] - u2) / _F32(spec.slope_rise_m), _F32(0.0)).astype(_F32)
                ratio[some] = np.where(hit2, r, ratio[some])
            found[side] = (best, wb, ratio, _edge_turn(reach, owner, width_w, jb, ob))
        (u_plus, w_plus, r_plus, t_plus), (u_minus, w_minus, r_minus, t_minus) = found[0], found[1]
        du = (u_plus + u_minus).astype(_F32)
        dw = (w_plus - w_minus).astype(_F32)
        dist = np.sqrt(du * du + dw * dw).astype(_F32)
        with np.errstate(divide="ignore", invalid="ignore"):
            if spec.antipodal_test == "squeezed":
                root = np.sqrt((_F32(1.0) + t_plus * t_plus) * (_F32(1.0) + t_minus * t_minus))
                half = ((t_plus + t_minus) / (root + _F32(1.0) - t_plus * t_minus)).astype(_F32)
                c_plus = _F32(1.0) / np.sqrt(_F32(1.0) + half * half + r_plus * r_plus)
                c_minus = _F32(1.0) / np.sqrt(_F32(1.0) + half * half + r_minus * r_minus)
            else:
                c_plus = du / (dist * np.sqrt(_F32(1.0) + r_plus * r_plus))
                c_minus = du / (dist * np.sqrt(_F32(1.0) + r_minus * r_minus))
        anti = np.where(both & (dist > 0), np.minimum(c_plus, c_minus), _F32(0.0)).astype(_F32)
        cos_limit = _F32(1.0 / np.sqrt(1.0 + spec.friction**2))
        fail |= np.where(both & (anti < cos_limit), NOT_ANTIPODAL, 0).astype(np.int32)
        ol, xl, yl, al = o[lanes], x[lanes], y[lanes], a[lanes]
        mid = (ol + ((u_plus - u_minus) * _F32(0.5))[:, None] * xl + ((w_plus + w_minus) * _F32(0.5))[:, None] * yl + tip[lanes][:, None] * al).astype(_F32)
        centre[lanes] = np.where(both[:, None], mid, ol)
        width[lanes] = np.where(both, du, _F32(0.0))
        offset[lanes] = np.where(both, dw, _F32(0.0))
        antipodal[lanes] = anti
        failure[lanes] = fail
    return JawGrasps(target=target, failure=failure, width_m=width, depth_m=(-tip).astype(_F32), centre=centre, antipodal=antipodal, offset_m=offset)


def label_reference(model, view, scene, field: HeightField | None = None) -> LabelMaps:
    """`JawContactModel.label` with every yaw's frame made by `GraspPoses.from_approach` of repeated axes, its
    `GraspResults` built and scored by `wrench_resistance` on the host."""
    from biggrasp.plugins.jaw.model import best_angles, jaw_label_maps
    from biggrasp.quality import QualityContext, wrench_resistance

    mask = view.mask
    points = view.points_world()[mask]
    axes = model.approach(view, points, view.object_ids[mask])
    context = QualityContext.for_labels(view, scene, mask)
    k = model.spec.angles
    poses = GraspPoses.from_approach(np.repeat(points, k, axis=0), np.repeat(axes, k, axis=0), np.tile(yaw_angles(k), len(points)))
    every = model.evaluate(scene, poses, field)
    quality = wrench_resistance(every, QualityContext.of(view, scene, np.repeat(context.uv, model.spec.angles, axis=0)))
    best = np.arange(len(points)) * model.spec.angles + best_angles(quality, model.spec.angles)
    return jaw_label_maps(mask, every.take(best), quality[best], context)
