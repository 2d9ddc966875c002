"""The chameleon pad contact model as one Warp kernel (docs/grippers/chameleon_dhef.md).

One thread evaluates one grasp centre: it walks the pad's vertex chain along each of the N rays over
the scene height field, joins neighbouring chains into contact triangles on the fly and sums the
force terms. Only three chains (the first, the previous and the current ray) are kept, in registers.
The same source runs on ``cpu`` and ``cuda``; `reference.py` is the NumPy version the tests compare with.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from biggrasp.plugins.chameleon_dhef.result import GraspForces
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.render.heightfield import HeightField

# No fused multiply-add: CPU and CUDA then round every operation the same way, so labels agree
# across devices to float32 rounding instead of differing where a rule sits on a threshold.
# Nothing here is differentiated, so no adjoint code is generated (it halved the compile time).
wp.set_module_options({"fuse_fp": False, "enable_backward": False})

MAX_VERTICES = 48  # per ray; ChameleonSpec.max_vertices must not exceed it
_chain = wp.types.vector(length=MAX_VERTICES, dtype=wp.float32)

# End reasons of a chain, as in the reference.
_RIM, _DEPTH, _FLARE, _OBSTACLE, _PAD_LENGTH, _OWNER, _OWNER_WALL, _PROFILE_END = 0, 1, 2, 3, 4, 5, 6, 7


@wp.struct
class _Field:
    height: wp.array2d(dtype=wp.float32)
    owner: wp.array2d(dtype=wp.int32)
    ox: float
    oy: float
    cell: float


@wp.struct
class _Pad:
    r_head: float
    r_rim: float
    height: float
    max_depth: float
    pad_length: float
    d_step: float
    r_step: float
    samples: int
    obstacle_tol: float
    seal_depth: float


@wp.func
def _sample(f: _Field, x: float, y: float):
    """Height (bilinear) and owner (nearest cell) at (x, y): `HeightField.sample`'s rule; (0, -1) off the grid."""
    ny = f.height.shape[0]
    nx = f.height.shape[1]
    fx = (x - f.ox) / f.cell
    fy = (y - f.oy) / f.cell
    if fx < 0.0 or fy < 0.0 or fx > float(nx - 1) or fy > float(ny - 1):
        return 0.0, -1
    ix0 = wp.clamp(int(wp.floor(fx)), 0, wp.max(nx - 2, 0))
    iy0 = wp.clamp(int(wp.floor(fy)), 0, wp.max(ny - 2, 0))
    tx = wp.clamp(fx - float(ix0), 0.0, 1.0)
    ty = wp.clamp(fy - float(iy0), 0.0, 1.0)
    ix1 = wp.min(ix0 + 1, nx - 1)
    iy1 = wp.min(iy0 + 1, ny - 1)
    top = f.height[iy0, ix0] * (1.0 - tx) + f.height[iy0, ix1] * tx
    bottom = f.height[iy1, ix0] * (1.0 - tx) + f.height[iy1, ix1] * tx
    jx = wp.clamp(int(wp.floor(fx + 0.5)), 0, nx - 1)
    jy = wp.clamp(int(wp.floor(fy + 0.5)), 0, ny - 1)
    return top * (1.0 - ty) + bottom * ty, f.owner[jy, jx]


@wp.func
def _flare_gap(pad: _Pad, r: float, z: float) -> float:
    """g = r - rho(z): positive where the surface lies outside the undeformed pad (rule 8)."""
    return r - (pad.r_head + wp.max(-z, 0.0) * (pad.r_rim - pad.r_head) / pad.height)


@wp.func
def _walk(f: _Field, pad: _Pad, px: float, py: float, pz: float, target: int, c: float, s: float):
    """The vertex chain of one ray: radii, heights (relative to P), vertex count, end reason, end depth."""
    rs = _chain()
    zs = _chain()
    n = int(1)  # vertex 0 is P itself (r = 0, z = 0)
    arc = float(0.0)
    next_arc = pad.d_step  # arc length of the next vertex: k * d_step, k = 1, 2, ...
    r0 = float(0.0)
    z0 = float(0.0)
    reason = int(_PROFILE_END)
    end_r = float(0.0)
    end_z = float(0.0)
    for i in range(pad.samples):
        r1 = float(i + 1) * pad.r_step
        x = px + r1 * c
        y = py + r1 * s
        h1, o1 = _sample(f, x, y)
        z1 = h1 - pz
        dr = r1 - r0
        dz = z1 - z0
        seg = wp.sqrt(dr * dr + dz * dz)
        t = float(2.0)
        why = int(-1)
        if r1 > pad.r_rim:
            tt = (pad.r_rim - r0) / dr
            if tt < t:
                t = tt
                why = _RIM
        if z1 < -pad.max_depth:
            tt = (-pad.max_depth - z0) / dz
            if tt < t:
                t = tt
                why = _DEPTH
        g1 = _flare_gap(pad, r1, z1)
        if g1 > 0.0:
            g0 = _flare_gap(pad, r0, z0)
            tt = g0 / (g0 - g1)
            if tt < t:
                t = tt
                why = _FLARE
        if z1 > pad.obstacle_tol:
            tt = (pad.obstacle_tol - z0) / dz
            if tt < t:
                t = tt
                why = _OBSTACLE
        if arc + seg > pad.pad_length:
            tt = (pad.pad_length - arc) / seg
            if tt < t:
                t = tt
                why = _PAD_LENGTH
        if o1 != target:
            if z1 >= z0:
                if 0.0 < t:
                    t = 0.0
                    why = _OWNER
            else:
                if 1.0 < t:
                    t = 1.0
                    why = _OWNER_WALL
        if i + 1 == pad.samples:
            if 1.0 < t:
                t = 1.0
                why = _PROFILE_END
        stop = why >= 0
        reach = seg
        if stop:
            reach = t * seg
        # Vertices every d_step of arc inside the walked part (rule 7); one within 1e-9 m of the end merges into it.
        while next_arc < arc + reach - 1.0e-9 and n < MAX_VERTICES - 1:
            u = (next_arc - arc) / seg
            rs[n] = r0 + u * dr
            zs[n] = z0 + u * dz
            n += 1
            next_arc = float(n) * pad.d_step
        if stop:
            end_r = r0 + t * dr
            end_z = z0 + t * dz
            reason = why
            break
        arc += seg
        r0 = r1
        z0 = z1
    if end_r * end_r + end_z * end_z > 1.0e-18:
        rs[n] = end_r
        zs[n] = end_z
        n += 1
    return rs, zs, n, reason, end_z


@wp.func
def _seal_ok(pad: _Pad, n: int, reason: int, end_z: float) -> int:
    if n < 2 or reason == _OBSTACLE:
        return 0
    if (reason == _OWNER or reason == _OWNER_WALL) and end_z > -pad.seal_depth:
        return 0
    return 1


@wp.func
def _point(r: float, z: float, c: float, s: float) -> wp.vec3:
    return wp.vec3(r * c, r * s, z)


@wp.func
def _triangle(a: wp.vec3, b: wp.vec3, cc: wp.vec3) -> wp.vec4:
    """(A n_x, A n_y, A n_z, A) of triangle a, b, c; zeros if degenerate (A < 1e-12 m^2)."""
    w = wp.cross(b - a, cc - a)
    twice = wp.length(w)
    if twice < 2.0e-12:
        return wp.vec4(0.0, 0.0, 0.0, 0.0)
    return wp.vec4(0.5 * w[0], 0.5 * w[1], 0.5 * w[2], 0.5 * twice)


@wp.func
def _add(acc: wp.vec4d, t: wp.vec4) -> wp.vec4d:
    """Accumulate (A n_x, A n_y, A n_z, A) of a float32 triangle into float64 sums."""
    return acc + wp.vec4d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]), wp.float64(t[3]))


@wp.func
def _side(t: wp.vec4) -> wp.float64:
    """A |n_xy| of a triangle, the area its wrap friction acts on (eq. 14)."""
    return wp.float64(wp.sqrt(t[0] * t[0] + t[1] * t[1]))


@wp.func
def _join(ra: _chain, za: _chain, na: int, ca: float, sa: float, rb: _chain, zb: _chain, nb: int, cb: float, sb: float):
    """Float64 sums over the triangles between two neighbouring chains: (A n, A) and A |n_xy|.

    Triangles are float32, sums float64, so the walls' cancelling normals leave an accurate direction.
    """
    acc = wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    side = wp.float64(0.0)
    m = wp.min(na, nb)
    for k in range(m - 1):
        a0 = _point(ra[k], za[k], ca, sa)
        a1 = _point(ra[k + 1], za[k + 1], ca, sa)
        b0 = _point(rb[k], zb[k], cb, sb)
        b1 = _point(rb[k + 1], zb[k + 1], cb, sb)
        t1 = _triangle(a0, a1, b1)
        t2 = _triangle(a0, b1, b0)
        acc = _add(_add(acc, t1), t2)
        side += _side(t1) + _side(t2)
    if na > nb:
        bl = _point(rb[nb - 1], zb[nb - 1], cb, sb)
        for k in range(nb - 1, na - 1):
            t3 = _triangle(_point(ra[k], za[k], ca, sa), _point(ra[k + 1], za[k + 1], ca, sa), bl)
            acc = _add(acc, t3)
            side += _side(t3)
    if nb > na:
        al = _point(ra[na - 1], za[na - 1], ca, sa)
        for k in range(na - 1, nb - 1):
            t4 = _triangle(al, _point(rb[k + 1], zb[k + 1], cb, sb), _point(rb[k], zb[k], cb, sb))
            acc = _add(acc, t4)
            side += _side(t4)
    return acc, side


@wp.func
def _min_z(zs: _chain, n: int) -> float:
    m = float(0.0)
    for k in range(n):
        m = wp.min(m, zs[k])
    return m


@wp.kernel
def _grasp_kernel(
    f: _Field,
    pad: _Pad,
    points: wp.array(dtype=wp.vec2),
    directions: wp.array(dtype=wp.vec2),
    p_air: float,
    p_in: float,
    mu: float,
    airtight: int,
    max_force: float,
    out_vac: wp.array(dtype=float),
    out_wrap: wp.array(dtype=float),
    out_infl: wp.array(dtype=float),
    out_fz: wp.array(dtype=float),
    out_q: wp.array(dtype=float),
    out_dir: wp.array(dtype=wp.vec3),
    out_step: wp.array(dtype=float),
    out_sealed: wp.array(dtype=wp.int32),
    out_area: wp.array(dtype=float),
    out_target: wp.array(dtype=wp.int32),
):
    g = wp.tid()
    px = points[g][0]
    py = points[g][1]
    pz, target = _sample(f, px, py)
    sealed = airtight
    acc = wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    side = wp.float64(0.0)
    low = float(0.0)
    rays = directions.shape[0]
    c0 = directions[0][0]
    s0 = directions[0][1]
    r_first, z_first, n_first, why, end_z = _walk(f, pad, px, py, pz, target, c0, s0)
    sealed = sealed * _seal_ok(pad, n_first, why, end_z)
    low = wp.min(low, _min_z(z_first, n_first))
    r_prev = r_first
    z_prev = z_first
    n_prev = n_first
    c_prev = c0
    s_prev = s0
    for j in range(1, rays):
        c = directions[j][0]
        s = directions[j][1]
        r_cur, z_cur, n_cur, why_j, end_zj = _walk(f, pad, px, py, pz, target, c, s)
        sealed = sealed * _seal_ok(pad, n_cur, why_j, end_zj)
        low = wp.min(low, _min_z(z_cur, n_cur))
        a_acc, a_side = _join(r_prev, z_prev, n_prev, c_prev, s_prev, r_cur, z_cur, n_cur, c, s)
        acc += a_acc
        side += a_side
        r_prev = r_cur
        z_prev = z_cur
        n_prev = n_cur
        c_prev = c
        s_prev = s
    a_acc, a_side = _join(r_prev, z_prev, n_prev, c_prev, s_prev, r_first, z_first, n_first, c0, s0)
    acc += a_acc
    side += a_side
    an = wp.vec3(float(acc[0]), float(acc[1]), float(acc[2]))
    area = float(acc[3])
    vac = float(0.0)
    if sealed == 1:
        vac = p_air * an[2]
    wrap = mu * p_in * float(side)
    infl = -p_in * an[2]
    fz = vac + wrap + infl
    out_vac[g] = vac
    out_wrap[g] = wrap
    out_infl[g] = infl
    out_fz[g] = fz
    out_q[g] = wp.exp(-(1.0 - fz / max_force))
    an_d = wp.vec3d(acc[0], acc[1], acc[2])
    norm = wp.length(an_d)
    if norm > wp.float64(1.0e-12):
        d = an_d / norm
        out_dir[g] = wp.vec3(float(d[0]), float(d[1]), float(d[2]))
    else:
        out_dir[g] = wp.vec3(0.0, 0.0, 1.0)
    out_step[g] = wp.max(0.0, -low)
    out_sealed[g] = sealed
    out_area[g] = area
    out_target[g] = target


def ray_directions(spec: ChameleonSpec) -> np.ndarray:
    """(N, 2) float32 unit vectors (cos θ_j, sin θ_j), θ_j = j Δθ in float32; shared with the reference."""
    theta = np.arange(spec.rays, dtype=np.float32) * np.float32(spec.rotation_step_rad)
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1).astype(np.float32)


def evaluate_grasps(heightfield: HeightField, points_xy: np.ndarray, spec: ChameleonSpec, device: str = "cpu") -> GraspForces:
    """Evaluate top-down chameleon grasps centred at world points over a height field.

    Parameters
    ----------
    heightfield : the scene's top surface and owners (`biggrasp.render.render_heightfield`).
    points_xy : (G, 2) world x, y of the grasp centres, metres.
    spec : gripper and model parameters.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.
    """
    points_xy = np.ascontiguousarray(points_xy, dtype=np.float32)
    if points_xy.ndim != 2 or points_xy.shape[1] != 2:
        raise ValueError(f"points_xy must be (G, 2), got {points_xy.shape}")
    if spec.max_vertices > MAX_VERTICES:
        raise ValueError(
            f"distance_step_m {spec.distance_step_m} gives {spec.max_vertices} vertices per ray along the "
            f"{spec.pad_length_m:.4f} m pad; the kernel holds at most {MAX_VERTICES}"
        )
    wp.init()
    f = _Field()
    f.height = wp.array(heightfield.height, dtype=wp.float32, device=device)
    f.owner = wp.array(heightfield.owner, dtype=wp.int32, device=device)
    f.ox = float(np.float32(heightfield.origin_xy[0]))
    f.oy = float(np.float32(heightfield.origin_xy[1]))
    f.cell = float(np.float32(heightfield.cell_m))
    pad = _Pad()
    pad.r_head = spec.head_radius_m
    pad.r_rim = spec.bottom_radius_m
    pad.height = spec.pad_height_m
    pad.max_depth = spec.max_depth_m
    pad.pad_length = spec.pad_length_m
    pad.d_step = spec.distance_step_m
    pad.r_step = spec.profile_step_m
    pad.samples = spec.profile_samples
    pad.obstacle_tol = spec.obstacle_tol_m
    pad.seal_depth = spec.seal_min_depth_m
    n = len(points_xy)
    outs = {name: wp.zeros(n, dtype=float, device=device) for name in ("vac", "wrap", "infl", "fz", "q", "step", "area")}
    out_dir = wp.zeros(n, dtype=wp.vec3, device=device)
    out_sealed = wp.zeros(n, dtype=wp.int32, device=device)
    out_target = wp.zeros(n, dtype=wp.int32, device=device)
    if n:
        wp.launch(
            _grasp_kernel,
            dim=n,
            inputs=[
                f,
                pad,
                wp.array(points_xy, dtype=wp.vec2, device=device),
                wp.array(ray_directions(spec), dtype=wp.vec2, device=device),
                spec.p_air_pa,
                spec.p_in_pa,
                spec.friction,
                int(spec.airtight),
                spec.max_force_n,
            ],
            outputs=[
                outs["vac"], outs["wrap"], outs["infl"], outs["fz"], outs["q"], out_dir, outs["step"], out_sealed, outs["area"], out_target,
            ],
            device=device,
        )
    return GraspForces(
        force_vac_n=outs["vac"].numpy(),
        force_wrap_n=outs["wrap"].numpy(),
        force_infl_n=outs["infl"].numpy(),
        force_z_n=outs["fz"].numpy(),
        quality=outs["q"].numpy(),
        direction=out_dir.numpy(),
        step_m=outs["step"].numpy(),
        sealed=out_sealed.numpy().astype(bool),
        contact_area_m2=outs["area"].numpy(),
        target=out_target.numpy(),
    )
