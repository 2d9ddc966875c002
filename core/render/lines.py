"""Where lines along an approach axis meet a height field: the Warp function contact kernels call, and its
NumPy twin that their references use.

A gripper part at Q moved along -a (a the unit approach axis, a_z > 0) touches the surface at Q + t a, where
f(t) = z(Q + t a) - h(xy(Q + t a)) changes sign. `line_surface` searches from t = 0: for a vertical axis
the height field gives t directly (t = h(Q) - Q_z); otherwise it steps dt at a time, down while the line is
above the surface (f > 0, at most `down_steps`) or up while it is below (at most `up_steps`), and halves the
bracket it finds `bisections` times. The result is the bracket's midpoint, the owner at its lower (inside)
end, and whether a crossing was found. Steps from t = 0 find the crossing nearest the plane through Q;
surfaces the line reaches only past a gap are not seen, and a wall thinner than dt · sin(tilt) may be
stepped over. Both versions make the same float32 operations in the same order, so they agree bit for bit.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from biggrasp.render.heightfield import FieldArrays, HeightField, sample_field

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

_F32 = np.float32


@wp.func
def line_gap(f: FieldArrays, q: wp.vec3, a: wp.vec3, t: float):
    """f(t) = z of Q + t a minus the surface height below it, and the owner there."""
    h, o = sample_field(f, q[0] + t * a[0], q[1] + t * a[1])
    return q[2] + t * a[2] - h, o


@wp.func
def line_surface(f: FieldArrays, q: wp.vec3, a: wp.vec3, dt: float, down_steps: int, up_steps: int, bisections: int):
    """(t, owner, found) of the line Q + t a on the height field (module docstring); found is 0 or 1."""
    if a[0] == 0.0 and a[1] == 0.0:
        h, o = sample_field(f, q[0], q[1])
        found = int(0)
        if o >= 0:
            found = 1
        return h - q[2], o, found
    f0, o0 = line_gap(f, q, a, 0.0)
    lo = float(0.0)
    hi = float(0.0)
    o_lo = o0
    found = int(0)
    if f0 > 0.0:
        for k in range(1, down_steps + 1):
            t = -float(k) * dt
            fk, ok = line_gap(f, q, a, t)
            if fk <= 0.0:
                lo = t
                o_lo = ok
                found = 1
                break
            hi = t
    else:
        for k in range(1, up_steps + 1):
            t = float(k) * dt
            fk, ok = line_gap(f, q, a, t)
            if fk > 0.0:
                hi = t
                found = 1
                break
            lo = t
            o_lo = ok
    if found == 0:
        return lo, -1, 0
    for _k in range(bisections):
        mid = (lo + hi) * 0.5
        fm, om = line_gap(f, q, a, mid)
        if fm > 0.0:
            hi = mid
        else:
            lo = mid
            o_lo = om
    return (lo + hi) * 0.5, o_lo, 1


def line_gap_reference(field: HeightField, q: np.ndarray, a: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`line_gap` for (L,) lines at once: f (L,) float32 and the owner (L,) int32."""
    x = q[:, 0] + t * a[:, 0]
    y = q[:, 1] + t * a[:, 1]
    h, o = field.sample(np.stack([x, y], axis=-1))
    return (q[:, 2] + t * a[:, 2] - h).astype(_F32), o


def line_surface_reference(
    field: HeightField, q: np.ndarray, a: np.ndarray, dt: float, down_steps: int, up_steps: int, bisections: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`line_surface` in NumPy for (L, 3) float32 points `q` and unit axes `a`: t (L,) float32, owner (L,)
    int32, found (L,) bool."""
    q = np.ascontiguousarray(q, dtype=_F32).reshape(-1, 3)
    a = np.ascontiguousarray(a, dtype=_F32).reshape(-1, 3)
    dt = _F32(dt)
    n = len(q)
    t_out = np.zeros(n, _F32)
    o_out = np.full(n, -1, np.int32)
    found = np.zeros(n, bool)
    vertical = (a[:, 0] == 0) & (a[:, 1] == 0)
    if vertical.any():
        h, o = field.sample(q[vertical][:, :2])
        t_out[vertical] = (h - q[vertical][:, 2]).astype(_F32)
        o_out[vertical] = o
        found[vertical] = o >= 0
    idx = np.nonzero(~vertical)[0]
    if len(idx) == 0:
        return t_out, o_out, found
    qq, aa = q[idx], a[idx]
    m = len(idx)
    f0, o0 = line_gap_reference(field, qq, aa, np.zeros(m, _F32))
    lo = np.zeros(m, _F32)
    hi = np.zeros(m, _F32)
    o_lo = o0.copy()
    ok = np.zeros(m, bool)
    down = f0 > 0
    active = down.copy()  # stepping down
    for k in range(1, down_steps + 1):
        if not active.any():
            break
        t = np.full(m, -_F32(k) * dt, _F32)
        fk, okk = line_gap_reference(field, qq, aa, t)
        hit = active & (fk <= 0)
        lo[hit], o_lo[hit], ok[hit] = t[hit], okk[hit], True
        step = active & ~hit
        hi[step] = t[step]
        active = step
    active = ~down
    for k in range(1, up_steps + 1):
        if not active.any():
            break
        t = np.full(m, _F32(k) * dt, _F32)
        fk, okk = line_gap_reference(field, qq, aa, t)
        hit = active & (fk > 0)
        hi[hit], ok[hit] = t[hit], True
        step = active & ~hit
        lo[step], o_lo[step] = t[step], okk[step]
        active = step
    for _ in range(bisections):
        mid = ((lo + hi) * _F32(0.5)).astype(_F32)
        fm, om = line_gap_reference(field, qq, aa, mid)
        above = fm > 0
        hi = np.where(ok & above, mid, hi)
        below = ok & ~above
        lo = np.where(below, mid, lo)
        o_lo = np.where(below, om, o_lo)
    t_res = np.where(ok, ((lo + hi) * _F32(0.5)).astype(_F32), lo)
    t_out[idx] = t_res
    o_out[idx] = np.where(ok, o_lo, -1)
    found[idx] = ok
    return t_out, o_out, found
