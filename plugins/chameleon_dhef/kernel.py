"""The chameleon pad contact model as Warp kernels (docs/grippers/chameleon_dhef.md).

A grasp follows the surface under each of the N rays in the pad's frame, walks the pad's vertex chain
along it from the face, joins neighbouring chains into contact triangles and sums the force terms. The face
reaches the grasp point O unless the first touch (the highest surface sample under the head) rises more than
δ_c above it; then it rests on the first touch. The surface samples along a ray depend neither on the face
level nor on where a chain ends, so they can be taken before the walks that read them. Two launch layouts do
this with the same functions and give the same results bit for bit:

- ``split`` (the default on CUDA), six launches over chunks of grasps, none keeping an array per thread:
  a thread per grasp finds the pad frame and O (`_centre_kernel`); a thread per (grasp, ray) takes every
  sample of that ray out to the rim, bisecting every drop (`_sample_kernel`: the samples depend neither
  on the face level nor on where the chain ends, so taking them all up front gives the values the walks
  would take, at the cost of the samples past a chain's end and beyond the head); a thread per (grasp,
  ray) walks that ray's chain from O over those samples (`_first_walk_kernel`); a thread per grasp takes
  the first touch over its rays, so the face level and the target (`_face_kernel`); a thread per (grasp,
  ray) walks again from that face where it does not reach O (`_second_walk_kernel`); a thread per grasp
  joins the chains and sums the forces in the reference's order (`_sum_kernel`). Chains, samples and
  per-ray results live in scratch arrays whose last index is the column j C + g (ray j, grasp g of a
  chunk of C), so the 32 threads of a warp walk one ray of 32 neighbouring grasps and touch consecutive
  words. Only `_sample_kernel` looks the height field up, and the walks keep only the chain's scalars:
  built for sm_90 (ptxas, `benchmarks/cuda_build.py`, no GPU needed) and uncapped, the sampling kernel took
  120 registers and the two walks 72 and 72, none spilling, where the walks that also took their samples took
  204 and 234, and the single kernel before the split layout 255 registers and 5,208 bytes of stack with
  3,100 bytes of spill stores. They are now capped at `SPLIT_MAX_REGISTERS` (below), the sampling kernel
  spilling about 270 bytes a thread, which more resident warps repay.
- ``fused`` (the default on the CPU, whose launches run their threads one after another), one thread per
  grasp: it takes every ray's samples under the head first (`_head_scan`), so the first touch, the face level
  and the target, then walks its rays in turn once, from that face, and joins each pair of chains as soon as
  the second exists; it keeps three chains (the first, the previous and the current ray's), so they stay in
  cache, and on the CPU the samples under the head, which the walks read back instead of searching again.

Either layout computes the grasps in the order given or, the default on CUDA, in spatial order
(`biggrasp.grasp_order`: sorted by the Z-order of their points on the height field's grid, the results put
back), so that the 32 threads of a warp take nearly the same paths; the results are the same bit for bit.

`reference.py` is the NumPy version the tests compare with.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import warp as wp

from biggrasp.grasp_order import gather, scatter, spatial_order
from biggrasp.plugins.chameleon_dhef.result import GraspForces
from biggrasp.plugins.chameleon_dhef.rules import (
    CAP_ARC_SLACK_M,
    CAP_FACING_COS,
    FRAME_SWITCH,
    JUMP_BISECTIONS,
    JUMP_SLOPE,
    BRACKET_TOL_M,
    NEWTON_MAX_STEPS,
    NEWTON_MIN_SLOPE,
    RADIUS_SLACK_M,
    ROOT_STEPS,
    ROOT_TOL_M,
    ray_directions,
)
from biggrasp.plugins.chameleon_dhef.spec import MAX_VERTICES_PER_RAY, ChameleonSpec
from biggrasp.render.heightfield import FieldArrays, HeightField, sample_field, sample_field_slope

Layout = Literal["split", "fused"]
LAYOUTS: tuple[str, ...] = ("split", "fused")
# The CPU runs a launch's threads one after another: there one thread per grasp keeping its chains in cache
# is fastest. CUDA needs many small threads: one per grasp and ray (see the module docstring).
DEFAULT_LAYOUT: dict[str, Layout] = {"cpu": "fused", "cuda": "split"}
# The order grasps are computed in (`biggrasp.grasp_order`): as given, or sorted so that neighbours run side by
# side in a CUDA warp. The results are the same bit for bit; only the time differs.
Order = Literal["given", "spatial"]
ORDERS: tuple[str, ...] = ("given", "spatial")
DEFAULT_ORDER: dict[str, Order] = {"cpu": "given", "cuda": "spatial"}

# No fused multiply-add: CPU and CUDA then round every operation the same way, so labels agree
# across devices to float32 rounding instead of differing where a rule sits on a threshold.
# Nothing here is differentiated, so no adjoint code is generated (it halved the compile time).
# No loop is unrolled: Warp copies the body of every loop over a constant range of up to 16, and the root
# search's 16 steps and a drop's 6 halvings each inline the height-field sampler (unrolled, the walk kernels
# that took their own samples took 255 registers for sm_90 and about 2 KB of stack with spills).
# On the CPU no SLP vectorization (Warp's flags, read at import, plus -fno-slp-vectorize): it packs scalar and
# vec3 float operations into SIMD registers, and the walks are chains of dependent scalar operations where the
# shuffles in and out only add latency; without it a whole scene labels 6-7 % faster, with the same bits.
_CPU_FLAGS = ("-march=native" if wp.config.cpu_compiler_flags is None else wp.config.cpu_compiler_flags) + " -fno-slp-vectorize"
wp.set_module_options({"fuse_fp": False, "enable_backward": False, "max_unroll": 1, "cpu_compiler_flags": _CPU_FLAGS})

_CHAIN_SLOTS = 3  # the first ray's chain, the previous ray's, the current ray's
# The split layout's per-ray kernels and its sum on CUDA: at most 64 registers a thread and blocks of 64
# threads. The sampling kernel needs 120 registers uncapped, so only two blocks of 256 threads (16 warps) fit
# on an SM; its look-ups are latency-bound and a warp's lanes wait on the slowest thread's searches, so
# twice the resident warps hide more of that latency than the spills (about 280 B a thread, ptxas) cost.
# On one H100, kernels alone, 1 M drawn grasps along the normal: 5.63 -> 6.69 M grasps/s for the cap alone,
# 7.02 M with blocks of 64 (more blocks to schedule as warps finish unevenly); the results the same bit for
# bit. Tighter caps (48, 56) gained nothing straight down; shared-memory spilling was slower.
SPLIT_MAX_REGISTERS = 64
SPLIT_BLOCK_DIM = 64
_R, _Z = 0, 1  # chains[_R or _Z, vertex, column]: radii and heights of a chain, relative to the face centre
_NONE = wp.constant(MAX_VERTICES_PER_RAY)  # no vertex of the chain touches the surface
_TOL = wp.constant(ROOT_TOL_M)
_NEWTON_MIN = wp.constant(NEWTON_MIN_SLOPE)
_NEWTON_REACH = wp.constant(NEWTON_MAX_STEPS)
_BRACKET_TOL = wp.constant(BRACKET_TOL_M)
_ROOT_STEPS = wp.constant(ROOT_STEPS)
_BISECT = wp.constant(JUMP_BISECTIONS)
_JUMP_SLOPE = wp.constant(JUMP_SLOPE)
_FRAME_SWITCH = wp.constant(FRAME_SWITCH)
_CAP_COS = wp.constant(CAP_FACING_COS)

# End reasons of a chain, as in the reference (rules.CHAIN_END_REASONS).
_RIM, _DEPTH, _FLARE, _PAD_LENGTH, _OWNER, _OWNER_WALL, _PROFILE_END = 0, 1, 2, 3, 4, 5, 6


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
    conform: float
    seal_lip: float
    head_limit: float
    lip_limit: float
    jump: float
    cap_limit: float


@wp.func
def _gap(f: FieldArrays, q: wp.vec3, a: wp.vec3, t: float):
    """f(t) = z of Q + t a minus the surface height below it, the owner there and the Newton slope
    (`reference._line_gap`)."""
    h, o, gx, gy = sample_field_slope(f, q[0] + t * a[0], q[1] + t * a[1])
    d = a[2] - (gx * a[0] + gy * a[1])
    if not (d >= _NEWTON_MIN * a[2]):
        d = a[2]
    return q[2] + t * a[2] - h, o, d


@wp.func
def _bracket(t: float, ft: float, o: int, t_lo: float, t_hi: float, o_lo: int, has_lo: int, has_hi: int):
    """The search's bracket after evaluating t (gap ft, owner o): t becomes its upper end where the line is
    above the surface (ft > 0), else its lower end with its owner."""
    if ft > 0.0:
        t_hi = t
        has_hi = 1
    else:
        t_lo = t
        o_lo = o
        has_lo = 1
    return t_lo, t_hi, o_lo, has_lo, has_hi


@wp.func
def _newton_next(t: float, ft: float, d: float, t_lo: float, t_hi: float, bracket: int, reach: float):
    """The search's next t: a Newton step of at most `reach`, bisection where a bracketed step leaves the
    bracket; an unbracketed search doubles its reach. Returns (t, reach)."""
    tn = t + wp.clamp(-ft / d, -reach, reach)
    if bracket == 1:
        if not (tn > wp.min(t_lo, t_hi) and tn < wp.max(t_lo, t_hi)):
            tn = (t_lo + t_hi) * 0.5
    else:
        reach = reach * 2.0
    return tn, reach


@wp.func
def _surface(f: FieldArrays, q: wp.vec3, a: wp.vec3, guess: float, r_step: float):
    """`reference.surface_along` for one line: t and the owner where Q + t a meets the surface."""
    if a[0] == 0.0 and a[1] == 0.0:
        h, o = sample_field(f, q[0], q[1])
        return h - q[2], o
    return _surface_tilted(f, q, a, guess, r_step)


@wp.func
def _surface_tilted(f: FieldArrays, q: wp.vec3, a: wp.vec3, guess: float, r_step: float):
    """The safeguarded Newton search of `_surface` for a tilted line (kept out of line: it is long)."""
    t = guess
    ft, o, d = _gap(f, q, a, t)
    if wp.abs(ft) <= _TOL:
        return t, o
    t_lo = float(0.0)
    t_hi = float(0.0)
    o_lo = int(0)
    has_lo = int(0)
    has_hi = int(0)
    t_lo, t_hi, o_lo, has_lo, has_hi = _bracket(t, ft, o, t_lo, t_hi, o_lo, has_lo, has_hi)
    reach = _NEWTON_REACH * r_step
    for _k in range(_ROOT_STEPS):
        bracket = has_lo * has_hi
        if bracket == 1 and wp.abs(t_hi - t_lo) <= _BRACKET_TOL:
            return t_lo, o_lo
        t, reach = _newton_next(t, ft, d, t_lo, t_hi, bracket, reach)
        ft, o, d = _gap(f, q, a, t)
        t_lo, t_hi, o_lo, has_lo, has_hi = _bracket(t, ft, o, t_lo, t_hi, o_lo, has_lo, has_hi)
        if wp.abs(ft) <= _TOL:
            return t, o
    if has_lo * has_hi == 0:
        return t, -1
    return t, o


@wp.func
def _flare_gap(pad: _Pad, r: float, z: float) -> float:
    """g = r - rho(z): positive where the surface lies outside the undeformed pad (rule 8)."""
    return r - (pad.r_head + wp.max(-z, 0.0) * (pad.r_rim - pad.r_head) / pad.height)


@wp.func
def _halve_drop(f: FieldArrays, pad: _Pad, o: wp.vec3, a: wp.vec3, u: wp.vec3, i: int, z1: float, z2: float, zi: float):
    """The halvings of a drop from sample i - 1 (height z1, z2 the one before) to i (zi), one look-up each:
    the innermost radii on either side of the drop (ra, rb) and the height guessed at ra."""
    slope = wp.clamp((z1 - z2) / pad.r_step, -_JUMP_SLOPE, _JUMP_SLOPE)
    half = (z1 - zi) * 0.5 * a[2]
    ra = float(i - 1) * pad.r_step
    za = z1
    rb = float(i) * pad.r_step
    for _k in range(_BISECT):
        rm = (ra + rb) * 0.5
        t = za + (rm - ra) * slope
        fm, om, dm = _gap(f, o + rm * u, a, t)
        if fm <= half:
            ra = rm
            za = t
        else:
            rb = rm
    return ra, za, rb


@wp.func
def _bisect_drop(f: FieldArrays, pad: _Pad, o: wp.vec3, a: wp.vec3, u: wp.vec3, i: int, z1: float, z2: float, zi: float):
    """`reference._bisect_jumps` for one drop: `_halve_drop`, then the two innermost points on their own
    sides (r, z, owner of each)."""
    ra, za, rb = _halve_drop(f, pad, o, a, u, i, z1, z2, zi)
    za2, oa = _surface(f, o + ra * u, a, za, pad.r_step)
    zb, ob = _surface(f, o + rb * u, a, zi, pad.r_step)
    return ra, za2, oa, rb, zb, ob


@wp.func
def _profile_step(
    f: FieldArrays, pad: _Pad, o: wp.vec3, a: wp.vec3, u: wp.vec3, i: int, z1: float, z2: float, o1: int, bisect: int, kept: int, zk: float, ok: int
):
    """Sample i of a ray (z1, z2, o1: the two samples before it and the owner at the last), and the points
    a steep step adds before it (when `bisect` is 1: once the chain has ended only the samples matter).
    Where `kept` is 1 the sample's height and owner are zk, ok (`_head_scan` took them) and not searched.

    Returns (count, r, z, owner): up to three polyline points in order, the two innermost points of the
    bisected step when the height drops by more than the jump slope, then the sample itself; count is
    1 or 3 and the points used are the last `count` ones.
    """
    r = float(i) * pad.r_step
    zi = zk
    oi = ok
    if kept == 0:
        guess = z1 + wp.clamp(z1 - z2, -pad.jump, pad.jump)
        zi, oi = _surface(f, o + r * u, a, guess, pad.r_step)
    rs = wp.vec3(0.0, 0.0, r)
    zs = wp.vec3(0.0, 0.0, zi)
    os = wp.vec3i(0, 0, oi)
    count = int(1)
    if bisect == 1 and z1 - zi > pad.jump:
        ra, za, oa, rb, zb, ob = _bisect_drop(f, pad, o, a, u, i, z1, z2, zi)
        rs = wp.vec3(ra, rb, r)
        zs = wp.vec3(za, zb, zi)
        os = wp.vec3i(oa, ob, oi)
        count = 3
    return count, rs, zs, os


# samples[i, field, column]: sample i of a ray, kept for the walk to read back (the samples along a ray do not
# depend on the face level, only the chain built from them does).
_S_COUNT, _S_RA, _S_ZA, _S_OA, _S_RB, _S_ZB, _S_OB, _S_Z, _S_O = 0, 1, 2, 3, 4, 5, 6, 7, 8
_SAMPLE_FIELDS = 9
_NO_CACHE, _CACHED, _HEAD = 0, 1, 2


@wp.func
def _cached_step(
    f: FieldArrays,
    pad: _Pad,
    o: wp.vec3,
    a: wp.vec3,
    u: wp.vec3,
    i: int,
    z1: float,
    z2: float,
    o1: int,
    bisect: int,
    samples: wp.array3d(dtype=wp.float32),
    sampled: wp.array(dtype=wp.int32),
    scol: int,
    mode: int,
):
    """`_profile_step` (mode _NO_CACHE), or read back from column `scol` of `samples`: every sample with the
    points its drop adds (mode _CACHED: `_sample_kernel` took them all), or the heights and owners of samples 1
    to `sampled[scol]` that `_head_scan` took (mode _HEAD: their drops are bisected here)."""
    if mode == _CACHED:
        n = int(samples[i, _S_COUNT, scol])
        prs = wp.vec3(0.0, 0.0, float(i) * pad.r_step)
        pzs = wp.vec3(0.0, 0.0, samples[i, _S_Z, scol])
        pos = wp.vec3i(0, 0, int(samples[i, _S_O, scol]))
        if n == 3:  # the points a drop adds (`_sample_kernel` writes them only then)
            prs = wp.vec3(samples[i, _S_RA, scol], samples[i, _S_RB, scol], prs[2])
            pzs = wp.vec3(samples[i, _S_ZA, scol], samples[i, _S_ZB, scol], pzs[2])
            pos = wp.vec3i(int(samples[i, _S_OA, scol]), int(samples[i, _S_OB, scol]), pos[2])
        return n, prs, pzs, pos
    kept = int(0)
    zk = float(0.0)
    ok = int(0)
    if mode == _HEAD and i <= sampled[scol]:
        kept = 1
        zk = samples[i, _S_Z, scol]
        ok = int(samples[i, _S_O, scol])
    return _profile_step(f, pad, o, a, u, i, z1, z2, o1, bisect, kept, zk, ok)


@wp.func
def _head_scan(
    f: FieldArrays,
    pad: _Pad,
    o: wp.vec3,
    a: wp.vec3,
    u: wp.vec3,
    centre_owner: int,
    samples: wp.array3d(dtype=wp.float32),
    sampled: wp.array(dtype=wp.int32),
    scol: int,
    keep: int,
):
    """The samples of one ray under the head, searched as `_walk_ray` searches them (they depend neither on
    the face level nor on the chain): the highest and its owner, and whether the seal lip holds on this ray.
    Where `keep` is 1 their heights and owners go to column `scol` of `samples` for the walk (mode _HEAD)."""
    head_max = float(0.0)
    head_owner = centre_owner
    lip_ok = int(1)
    z1 = float(0.0)
    z2 = float(0.0)
    if keep == 1:
        sampled[scol] = 0
    for i in range(1, pad.samples + 1):
        r = float(i) * pad.r_step
        if r > pad.head_limit:
            break
        guess = z1 + wp.clamp(z1 - z2, -pad.jump, pad.jump)
        zi, oi = _surface(f, o + r * u, a, guess, pad.r_step)
        z2 = z1
        z1 = zi
        if keep == 1:
            samples[i, _S_Z, scol] = zi
            samples[i, _S_O, scol] = float(oi)
            sampled[scol] = i
        if zi > head_max:
            head_max = zi
            head_owner = oi
        if r <= pad.lip_limit:
            if wp.abs(zi) > pad.conform or oi != centre_owner:
                lip_ok = 0
    return head_max, head_owner, lip_ok


@wp.func
def _walk_ray(
    f: FieldArrays,
    pad: _Pad,
    o: wp.vec3,
    a: wp.vec3,
    u: wp.vec3,
    centre_owner: int,
    lift: float,
    target: int,
    reached: int,
    chains: wp.array3d(dtype=wp.float32),
    ccol: int,
    samples: wp.array3d(dtype=wp.float32),
    sampled: wp.array(dtype=wp.int32),
    scol: int,
    mode: int,
):
    """The pad's vertex chain on one ray, the face `lift` above O, written to `chains[_R/_Z, :, ccol]`
    (radii and heights relative to the face centre); returns the vertex count, the index of the first
    vertex on the surface (contact is monotone along a chain), the end vertex's arc length; and from the
    samples under the head (taken on past the chain's end): the highest one (height above O, owner; 0 and
    the centre's owner if none is higher) and whether the face touches the centre's owner within δ_c of O
    out to the seal lip. `samples`, `sampled`, `scol`, `mode`: see `_cached_step`."""
    chains[_R, 0, ccol] = 0.0  # vertex 0 is the face centre (r = 0, z = 0)
    chains[_Z, 0, ccol] = 0.0
    n = int(1)
    first_contact = _NONE
    if reached == 1:
        first_contact = 0
    end_arc = float(0.0)
    arc = float(0.0)
    next_arc = pad.d_step
    r0 = float(0.0)
    z0 = float(0.0)
    touched0 = reached
    touched = reached
    head_max = float(0.0)
    head_owner = centre_owner
    lip_ok = int(1)
    z1 = float(0.0)
    z2 = float(0.0)
    o1 = centre_owner
    ended = int(0)
    for i in range(1, pad.samples + 1):
        if ended == 1 and float(i) * pad.r_step > pad.head_limit:
            break
        count, prs, pzs, pos = _cached_step(f, pad, o, a, u, i, z1, z2, o1, 1 - ended, samples, sampled, scol, mode)
        zi = pzs[2]
        oi = pos[2]
        if prs[2] <= pad.head_limit and zi > head_max:
            head_max = zi
            head_owner = oi
        if prs[2] <= pad.lip_limit:
            if wp.abs(zi) > pad.conform or oi != centre_owner:
                lip_ok = 0
        z2 = z1
        z1 = zi
        o1 = oi
        if ended == 1:
            continue
        for k in range(3 - count, 3):
            r1 = prs[k]
            zl = pzs[k] - lift
            o_k = pos[k]
            # the pad lies flat at the face level until the first point within δ_c of it
            if touched == 0 and zl >= -pad.conform:
                touched = 1
            z_1 = float(0.0)
            if touched == 1:
                z_1 = zl
            dr = r1 - r0
            dz = z_1 - z0
            seg = wp.sqrt(dr * dr + dz * dz)
            t = float(2.0)
            why = int(-1)
            if r1 > pad.r_rim:
                tt = (pad.r_rim - r0) / dr
                if tt < t:
                    t = tt
                    why = _RIM
            if z_1 < -pad.max_depth:
                tt = (-pad.max_depth - z0) / dz
                if tt < t:
                    t = tt
                    why = _DEPTH
            g1 = _flare_gap(pad, r1, z_1)
            if g1 > 0.0:
                g0 = _flare_gap(pad, r0, z0)
                tt = g0 / (g0 - g1)
                if tt < t:
                    t = tt
                    why = _FLARE
            if arc + seg > pad.pad_length:
                tt = (pad.pad_length - arc) / seg
                if tt < t:
                    t = tt
                    why = _PAD_LENGTH
            if touched == 1 and o_k != target:
                if z_1 >= z0:
                    if 0.0 < t:
                        t = 0.0
                        why = _OWNER
                else:
                    if 1.0 < t:
                        t = 1.0
                        why = _OWNER_WALL
            if i == pad.samples and k == 2:
                if 1.0 < t:
                    t = 1.0
                    why = _PROFILE_END
            stop = why >= 0
            contact = touched0 * touched
            reach = seg
            if stop:
                reach = t * seg
            # Vertices every d_step of arc inside the walked part (rule 7); one within 1e-9 m of the end merges into it.
            while next_arc < arc + reach - 1.0e-9 and n < MAX_VERTICES_PER_RAY - 1:
                uu = (next_arc - arc) / seg
                chains[_R, n, ccol] = r0 + uu * dr
                chains[_Z, n, ccol] = z0 + uu * dz
                if contact == 1 and first_contact == _NONE:
                    first_contact = n
                n += 1
                next_arc = float(n) * pad.d_step
            if stop:
                end_r = r0 + t * dr
                end_z = z0 + t * dz
                end_arc = arc + t * seg
                if end_r * end_r + end_z * end_z > 1.0e-18:
                    chains[_R, n, ccol] = end_r
                    chains[_Z, n, ccol] = end_z
                    if contact == 1 and first_contact == _NONE:
                        first_contact = n
                    n += 1
                elif contact == 1 and first_contact == _NONE:
                    first_contact = n - 1
                ended = 1
                break
            arc += seg
            r0 = r1
            z0 = z_1
            touched0 = touched
    return n, first_contact, end_arc, head_max, head_owner, lip_ok


@wp.func
def _vertex(chains: wp.array3d(dtype=wp.float32), col: int, k: int, c: float, s: float) -> wp.vec3:
    """Vertex k of the chain in column `col`, in the pad frame of its ray (direction cos c, sin s)."""
    r = chains[_R, k, col]
    return wp.vec3(r * c, r * s, chains[_Z, k, col])


@wp.func
def _triangle(a: wp.vec3, b: wp.vec3, cc: wp.vec3) -> wp.vec4:
    """(A n_x, A n_y, A n_z, A) of triangle a, b, c in the pad frame; zeros if degenerate (A < 1e-12 m^2)."""
    w = wp.cross(b - a, cc - a)
    twice = wp.length(w)
    if twice < 2.0e-12:
        return wp.vec4(0.0, 0.0, 0.0, 0.0)
    return wp.vec4(0.5 * w[0], 0.5 * w[1], 0.5 * w[2], 0.5 * twice)


@wp.struct
class _Sums:
    """Float64 sums over the contact triangles, Σ A n and Σ A, and over those the chamber pressure
    presses (all but the cap), Σ A |n_xy| and Σ A n_z."""

    an: wp.vec3d
    area: wp.float64
    wrap: wp.float64
    infl: wp.float64


@wp.func
def _zero_sums() -> _Sums:
    acc = _Sums()
    acc.an = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    acc.area = wp.float64(0.0)
    acc.wrap = wp.float64(0.0)
    acc.infl = wp.float64(0.0)
    return acc


@wp.func
def _add(acc: _Sums, t: wp.vec4, contact: int, head: int) -> _Sums:
    if contact == 1 and t[3] > 0.0:
        acc.an = acc.an + wp.vec3d(wp.float64(t[0]), wp.float64(t[1]), wp.float64(t[2]))
        acc.area = acc.area + wp.float64(t[3])
        if not (head == 1 and t[2] / t[3] >= _CAP_COS):
            acc.wrap = acc.wrap + wp.float64(wp.sqrt(t[0] * t[0] + t[1] * t[1]))
            acc.infl = acc.infl + wp.float64(t[2])
    return acc


@wp.func
def _arc_of(k: int, n: int, end_arc: float, d_step: float) -> float:
    """Pad arc length of vertex k of a chain of n: k Δd, the end vertex its own."""
    if k == n - 1:
        return end_arc
    return float(k) * d_step


@wp.func
def _join(
    acc: _Sums,
    pad: _Pad,
    chains: wp.array3d(dtype=wp.float32),
    col_a: int,
    na: int,
    fa: int,
    ea: float,
    ca: float,
    sa: float,
    col_b: int,
    nb: int,
    fb: int,
    eb: float,
    cb: float,
    sb: float,
) -> _Sums:
    """Add the triangles between two neighbouring chains (column, count, first contact, end arc,
    ray direction), in the reference's order. A triangle counts when its three vertices touch."""
    m = wp.min(na, nb)
    lim = pad.cap_limit
    for k in range(m - 1):
        a0 = _vertex(chains, col_a, k, ca, sa)
        a1 = _vertex(chains, col_a, k + 1, ca, sa)
        b0 = _vertex(chains, col_b, k, cb, sb)
        b1 = _vertex(chains, col_b, k + 1, cb, sb)
        contact1 = int(k >= fa and k + 1 >= fb)
        contact2 = int(k >= fa and k >= fb)
        arc_a0 = _arc_of(k, na, ea, pad.d_step)
        arc_a1 = _arc_of(k + 1, na, ea, pad.d_step)
        arc_b0 = _arc_of(k, nb, eb, pad.d_step)
        arc_b1 = _arc_of(k + 1, nb, eb, pad.d_step)
        head1 = int(arc_a0 <= lim and arc_a1 <= lim and arc_b1 <= lim)
        head2 = int(arc_a0 <= lim and arc_b1 <= lim and arc_b0 <= lim)
        acc = _add(acc, _triangle(a0, a1, b1), contact1, head1)
        acc = _add(acc, _triangle(a0, b1, b0), contact2, head2)
    if na > nb:
        kb = nb - 1
        bl = _vertex(chains, col_b, kb, cb, sb)
        arc_bl = _arc_of(kb, nb, eb, pad.d_step)
        for k in range(nb - 1, na - 1):
            contact = int(k >= fa and kb >= fb)
            head = int(_arc_of(k, na, ea, pad.d_step) <= lim and _arc_of(k + 1, na, ea, pad.d_step) <= lim and arc_bl <= lim)
            acc = _add(acc, _triangle(_vertex(chains, col_a, k, ca, sa), _vertex(chains, col_a, k + 1, ca, sa), bl), contact, head)
    if nb > na:
        ka = na - 1
        al = _vertex(chains, col_a, ka, ca, sa)
        arc_al = _arc_of(ka, na, ea, pad.d_step)
        for k in range(na - 1, nb - 1):
            contact = int(ka >= fa and k >= fb)
            head = int(arc_al <= lim and _arc_of(k + 1, nb, eb, pad.d_step) <= lim and _arc_of(k, nb, eb, pad.d_step) <= lim)
            acc = _add(acc, _triangle(al, _vertex(chains, col_b, k + 1, cb, sb), _vertex(chains, col_b, k, cb, sb)), contact, head)
    return acc


@wp.func
def _lowest(chains: wp.array3d(dtype=wp.float32), col: int, n: int, first_contact: int) -> float:
    """Lowest z of the chain's contact vertices (0 if none)."""
    m = float(0.0)
    for k in range(n):
        if k >= first_contact:
            m = wp.min(m, chains[_Z, k, col])
    return m


@wp.func
def _frame_x(a: wp.vec3) -> wp.vec3:
    ex = 1.0
    ey = 0.0
    if wp.abs(a[0]) >= _FRAME_SWITCH:
        ex = 0.0
        ey = 1.0
    d = ex * a[0] + ey * a[1] + 0.0 * a[2]
    x = wp.vec3(ex - d * a[0], ey - d * a[1], 0.0 - d * a[2])
    n = wp.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    return wp.vec3(x[0] / n, x[1] / n, x[2] / n)


@wp.struct
class _Force:
    p_air: float
    p_in: float
    mu: float
    airtight: int
    max_force: float


@wp.struct
class _Outputs:
    """Per grasp of the whole call (see `GraspForces`)."""

    vac: wp.array(dtype=float)
    wrap: wp.array(dtype=float)
    infl: wp.array(dtype=float)
    fz: wp.array(dtype=float)
    q: wp.array(dtype=float)
    dir: wp.array(dtype=wp.vec3)
    step: wp.array(dtype=float)
    sealed: wp.array(dtype=wp.int32)
    area: wp.array(dtype=float)
    target: wp.array(dtype=wp.int32)
    point: wp.array(dtype=wp.vec3)
    reached: wp.array(dtype=wp.int32)
    lift: wp.array(dtype=float)


@wp.func
def _write(out: _Outputs, g: int, force: _Force, acc: _Sums, low: float, a: wp.vec3, x: wp.vec3, y: wp.vec3, o: wp.vec3, target: int, reached: int, lip_ok: int, lift: float):
    """The forces (eqs. 13-19) of grasp g from its sums, written to `out`."""
    sealed = int(0)
    if force.airtight == 1 and target >= 1 and reached == 1 and lip_ok == 1:
        sealed = 1
    vac = float(0.0)
    if sealed == 1:
        vac = force.p_air * float(acc.an[2])
    wrap = force.mu * force.p_in * float(acc.wrap)
    infl = -force.p_in * float(acc.infl)
    fz = vac + wrap + infl
    out.vac[g] = vac
    out.wrap[g] = wrap
    out.infl[g] = infl
    out.fz[g] = fz
    out.q[g] = wp.exp(-(1.0 - fz / force.max_force))
    d = acc.an[0] * wp.vec3d(wp.float64(x[0]), wp.float64(x[1]), wp.float64(x[2]))
    d = d + acc.an[1] * wp.vec3d(wp.float64(y[0]), wp.float64(y[1]), wp.float64(y[2]))
    d = d + acc.an[2] * wp.vec3d(wp.float64(a[0]), wp.float64(a[1]), wp.float64(a[2]))
    norm = wp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if norm > wp.float64(1.0e-12):
        out.dir[g] = wp.vec3(float(d[0] / norm), float(d[1] / norm), float(d[2] / norm))
    else:
        out.dir[g] = a
    step = float(0.0)
    if target >= 1:
        step = wp.max(0.0, -low)
    out.step[g] = step
    out.sealed[g] = sealed
    out.area[g] = float(acc.area)
    out.target[g] = target
    out.point[g] = o
    out.reached[g] = reached
    out.lift[g] = lift


# ---- The split launches: one thread per (grasp, ray) walks a chain, one per grasp joins them. ----
#
# A launch covers a chunk of C grasps starting at grasp `start`. Per-grasp state lives in `_Poses[g]`,
# g = 0 .. C - 1; per-ray state in `_Rays[col]` with column col = j C + g for ray j, so that the threads of a
# warp (consecutive g, one ray) read and write consecutive addresses and walk neighbouring pixels' rays.


# The split layout's own search and sample step: the same operations as `_surface` and `_profile_step`
# (the layouts agree bit for bit), laid out with one look-up site each so that `_sample_kernel` stays at or
# under 128 registers for sm_90 without spilling (with `_surface` and `_profile_step` it takes 194). The fused
# layout keeps the others: on the CPU these run a few per cent slower.


@wp.func
def _search(f: FieldArrays, q: wp.vec3, a: wp.vec3, guess: float, r_step: float):
    """`_surface` (the same operations, so the same bits) with one height-field look-up site for the vertical
    case, the search's first evaluation and its steps: every inlined copy of the sampler costs registers."""
    vertical = a[0] == 0.0 and a[1] == 0.0
    t = guess
    t_lo = float(0.0)
    t_hi = float(0.0)
    o_lo = int(0)
    has_lo = int(0)
    has_hi = int(0)
    reach = _NEWTON_REACH * r_step
    o = int(0)
    for k in range(_ROOT_STEPS + 1):
        x = q[0]
        y = q[1]
        if not vertical:
            x = q[0] + t * a[0]
            y = q[1] + t * a[1]
        h, o, gx, gy = sample_field_slope(f, x, y)
        if vertical:
            return h - q[2], o
        d = a[2] - (gx * a[0] + gy * a[1])
        if not (d >= _NEWTON_MIN * a[2]):
            d = a[2]
        ft = q[2] + t * a[2] - h
        t_lo, t_hi, o_lo, has_lo, has_hi = _bracket(t, ft, o, t_lo, t_hi, o_lo, has_lo, has_hi)
        if wp.abs(ft) <= _TOL:
            return t, o
        if k == _ROOT_STEPS:
            break
        bracket = has_lo * has_hi
        if bracket == 1 and wp.abs(t_hi - t_lo) <= _BRACKET_TOL:
            return t_lo, o_lo
        t, reach = _newton_next(t, ft, d, t_lo, t_hi, bracket, reach)
    if has_lo * has_hi == 0:
        return t, -1
    return t, o


@wp.func
def _sample_step(f: FieldArrays, pad: _Pad, o: wp.vec3, a: wp.vec3, u: wp.vec3, i: int, z1: float, z2: float):
    """`_profile_step` with the drop bisected (the same operations, so the same bits), its three searches
    (the sample, then the innermost points on the drop's two sides) made in turn by one `_search` site."""
    r = float(i) * pad.r_step
    rq = r
    gq = z1 + wp.clamp(z1 - z2, -pad.jump, pad.jump)
    ra = float(0.0)
    rb = float(0.0)
    zi = float(0.0)
    oi = int(0)
    za = float(0.0)
    oa = int(0)
    count = int(1)
    for step in range(3):
        zq, oq = _search(f, o + rq * u, a, gq, pad.r_step)
        if step == 0:
            zi = zq
            oi = oq
            if not (z1 - zi > pad.jump):
                break
            ra, gq, rb = _halve_drop(f, pad, o, a, u, i, z1, z2, zi)
            rq = ra
            count = 3
        elif step == 1:
            za = zq
            oa = oq
            rq = rb
            gq = zi
        else:
            return count, wp.vec3(ra, rb, r), wp.vec3(za, zq, zi), wp.vec3i(oa, oq, oi)
    return count, wp.vec3(0.0, 0.0, r), wp.vec3(0.0, 0.0, zi), wp.vec3i(0, 0, oi)


@wp.struct
class _Poses:
    """Per grasp of a chunk: the pad frame, the grasp point O and the face found from the first walk."""

    x: wp.array(dtype=wp.vec3)
    y: wp.array(dtype=wp.vec3)
    o: wp.array(dtype=wp.vec3)
    centre_owner: wp.array(dtype=wp.int32)
    lift: wp.array(dtype=float)
    target: wp.array(dtype=wp.int32)
    reached: wp.array(dtype=wp.int32)
    lip: wp.array(dtype=wp.int32)


@wp.struct
class _Rays:
    """Per ray of a chunk's grasps (column j C + g): its chain, what the walk found under the head, and
    the ray's samples (`_sample_kernel`), which both walks read back."""

    chains: wp.array3d(dtype=wp.float32)
    n: wp.array(dtype=wp.int32)
    first: wp.array(dtype=wp.int32)
    end_arc: wp.array(dtype=float)
    low: wp.array(dtype=float)
    head_max: wp.array(dtype=float)
    head_owner: wp.array(dtype=wp.int32)
    lip: wp.array(dtype=wp.int32)
    samples: wp.array3d(dtype=wp.float32)
    sampled: wp.array(dtype=wp.int32)


@wp.kernel
def _centre_kernel(f: FieldArrays, pad: _Pad, points: wp.array(dtype=wp.vec3), approach: wp.array(dtype=wp.vec3), start: int, poses: _Poses):
    """Per grasp: the pad frame (x, y), the grasp point O and the owner there."""
    g = wp.tid()
    a = approach[start + g]
    x = _frame_x(a)
    poses.x[g] = x
    poses.y[g] = wp.vec3(a[1] * x[2] - a[2] * x[1], a[2] * x[0] - a[0] * x[2], a[0] * x[1] - a[1] * x[0])
    t0, centre_owner = _search(f, points[start + g], a, 0.0, pad.r_step)
    poses.o[g] = points[start + g] + t0 * a
    poses.centre_owner[g] = centre_owner


@wp.func
def _keep_one(samples: wp.array3d(dtype=wp.float32), col: int, i: int, z: float, o: int):
    """Sample i without a drop into column `col`: what `_cached_step` reads of a sample of count 1."""
    samples[i, _S_COUNT, col] = 1.0
    samples[i, _S_Z, col] = z
    samples[i, _S_O, col] = float(o)


@wp.func
def _keep_three(samples: wp.array3d(dtype=wp.float32), col: int, i: int, ra: float, za: float, oa: int, rb: float, zb: float, ob: int, z: float, o: int):
    """Sample i after a drop, with the innermost points on its two sides, into column `col`."""
    samples[i, _S_COUNT, col] = 3.0
    samples[i, _S_RA, col] = ra
    samples[i, _S_RB, col] = rb
    samples[i, _S_ZA, col] = za
    samples[i, _S_ZB, col] = zb
    samples[i, _S_Z, col] = z
    samples[i, _S_OA, col] = float(oa)
    samples[i, _S_OB, col] = float(ob)
    samples[i, _S_O, col] = float(o)


@wp.kernel(cuda_max_registers=SPLIT_MAX_REGISTERS)
def _sample_kernel(f: FieldArrays, pad: _Pad, approach: wp.array(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec2), start: int, count: int, poses: _Poses, rays: _Rays):
    """Per (grasp, ray): every sample of the ray out to the rim, each drop bisected, into `rays.samples`.
    The samples do not depend on the face level or on where a chain ends (a walk reads no more than it
    needs), so the walks take none themselves and keep no height-field look-up live. Only what the walks
    read is stored: the two points a drop adds only where it adds them, neither `sampled` nor the
    bisection flag (`_CACHED` reads neither)."""
    col = wp.tid()
    j = col // count
    g = col - j * count
    a = approach[start + g]
    u = dirs[j][0] * poses.x[g] + dirs[j][1] * poses.y[g]
    o = poses.o[g]
    z1 = float(0.0)
    z2 = float(0.0)
    for i in range(1, pad.samples + 1):
        n, prs, pzs, pos = _sample_step(f, pad, o, a, u, i, z1, z2)
        if n == 3:
            _keep_three(rays.samples, col, i, prs[0], pzs[0], pos[0], prs[1], pzs[1], pos[1], pzs[2], pos[2])
        else:
            _keep_one(rays.samples, col, i, pzs[2], pos[2])
        z2 = z1
        z1 = pzs[2]


@wp.func
def _walk_cached(pad: _Pad, col: int, centre_owner: int, lift: float, target: int, reached: int, rays: _Rays):
    """`_walk_ray` for column `col` over the samples `_sample_kernel` took (so no look-up, no pose); the
    chain, its count, first contact, end arc and lowest contact go to `rays`. Returns the highest sample
    under the head, its owner and the seal lip (see `_walk_ray`)."""
    f = FieldArrays()
    zero = wp.vec3(0.0, 0.0, 0.0)
    n, fc, e, hm, ho, lip = _walk_ray(f, pad, zero, zero, zero, centre_owner, lift, target, reached, rays.chains, col, rays.samples, rays.sampled, col, _CACHED)
    rays.n[col] = n
    rays.first[col] = fc
    rays.end_arc[col] = e
    rays.low[col] = _lowest(rays.chains, col, n, fc)
    return hm, ho, lip


@wp.kernel(cuda_max_registers=SPLIT_MAX_REGISTERS)
def _first_walk_kernel(count: int, pad: _Pad, poses: _Poses, rays: _Rays):
    """Per (grasp, ray): the chain with the face at O and the target the owner there, which is final where
    the face reaches O, and the samples under the head that decide that."""
    col = wp.tid()
    j = col // count
    g = col - j * count
    centre_owner = poses.centre_owner[g]
    hm, ho, lip = _walk_cached(pad, col, centre_owner, 0.0, centre_owner, 1, rays)
    rays.head_max[col] = hm
    rays.head_owner[col] = ho
    rays.lip[col] = lip


@wp.kernel
def _face_kernel(pad: _Pad, count: int, n_rays: int, poses: _Poses, rays: _Rays):
    """Per grasp: the first touch over all rays (the first highest in ray order), so the face level, the
    target and whether the chains must be walked again."""
    g = wp.tid()
    head_max = float(0.0)
    head_owner = poses.centre_owner[g]
    lip_ok = int(1)
    for j in range(n_rays):
        col = j * count + g
        if rays.head_max[col] > head_max:
            head_max = rays.head_max[col]
            head_owner = rays.head_owner[col]
        lip_ok = lip_ok * rays.lip[col]
    reached = int(head_max <= pad.conform)
    lift = float(0.0)
    target = poses.centre_owner[g]
    if reached == 0:
        lift = head_max
        target = head_owner
    poses.reached[g] = reached
    poses.lift[g] = lift
    poses.target[g] = target
    poses.lip[g] = lip_ok


@wp.kernel(cuda_max_registers=SPLIT_MAX_REGISTERS)
def _second_walk_kernel(count: int, pad: _Pad, poses: _Poses, rays: _Rays):
    """Per (grasp, ray) of the grasps whose face does not reach O: the chain from the face found."""
    col = wp.tid()
    g = col - (col // count) * count
    if poses.reached[g] == 1:
        return
    _walk_cached(pad, col, poses.centre_owner[g], poses.lift[g], poses.target[g], 0, rays)


@wp.kernel(cuda_max_registers=SPLIT_MAX_REGISTERS)
def _sum_kernel(pad: _Pad, approach: wp.array(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec2), start: int, count: int, force: _Force, poses: _Poses, rays: _Rays, out: _Outputs):
    """Per grasp: the triangles between neighbouring chains in the reference's order, and the forces."""
    g = wp.tid()
    target = poses.target[g]
    n_rays = dirs.shape[0]
    acc = _zero_sums()
    low = float(0.0)
    for j in range(n_rays):
        low = wp.min(low, rays.low[j * count + g])
    if target >= 1:
        for j in range(n_rays):
            ca = j * count + g
            jb = j + 1
            if jb == n_rays:
                jb = 0
            cb = jb * count + g
            acc = _join(acc, pad, rays.chains, ca, rays.n[ca], rays.first[ca], rays.end_arc[ca], dirs[j][0], dirs[j][1], cb, rays.n[cb], rays.first[cb], rays.end_arc[cb], dirs[jb][0], dirs[jb][1])
    _write(out, start + g, force, acc, low, approach[start + g], poses.x[g], poses.y[g], poses.o[g], target, poses.reached[g], poses.lip[g], poses.lift[g])


# Grasps per chunk of the split launches. The CPU runs a launch's threads one after another, so a chunk whose
# chains and samples (1.1 KB a ray) stay in its caches is best there. On CUDA a chunk of 262,144 grasps is
# 5.2 M threads per (grasp, ray) launch, many waves of an H100's 132 SMs, whose slowest warps then hold up a
# smaller share of it than with 65,536 (7.63 against 7.02 M grasps/s along the normal, same bits); its scratch
# takes about 5.8 GB, so `cuda_chunk` takes fewer where a quarter of the free memory does not hold it.
CPU_CHUNK = 64
CUDA_CHUNK = 262_144
CUDA_MIN_CHUNK = 4_096


def split_scratch_bytes(spec: ChameleonSpec) -> int:
    """Bytes of device scratch one grasp of a split-layout chunk takes: its rays' chains and samples, and the
    per-ray and per-grasp words."""
    per_ray = 4 * (2 * MAX_VERTICES_PER_RAY + (spec.profile_samples + 1) * _SAMPLE_FIELDS + 8)
    return spec.rays * per_ray + 4 * 14  # _Poses: x, y, o and five words


def cuda_chunk(spec: ChameleonSpec, device: str) -> int:
    """Grasps per split-layout chunk on a CUDA `device`: `CUDA_CHUNK`, or fewer (at least `CUDA_MIN_CHUNK`)
    where its scratch would take more than a quarter of the device's free memory."""
    fits = wp.get_device(device).free_memory // 4 // split_scratch_bytes(spec)
    return int(max(CUDA_MIN_CHUNK, min(CUDA_CHUNK, fits)))


def _launch_split(
    field: FieldArrays, pad: _Pad, points: wp.array, approach: wp.array, dirs: wp.array, force: _Force, out: _Outputs, spec: ChameleonSpec, device: str, chunk: int
) -> None:
    """The five split launches over chunks of at most `chunk` grasps."""
    n = points.shape[0]
    chunk = min(n, chunk)
    cols = chunk * spec.rays
    poses = _struct_of_arrays(
        _Poses(), chunk, device, x=wp.vec3, y=wp.vec3, o=wp.vec3, centre_owner=wp.int32, lift=float, target=wp.int32, reached=wp.int32,
        lip=wp.int32,
    )
    rays = _struct_of_arrays(
        _Rays(), cols, device, n=wp.int32, first=wp.int32, end_arc=float, low=float, head_max=float, head_owner=wp.int32, lip=wp.int32,
        sampled=wp.int32,
    )
    rays.chains = wp.empty((2, MAX_VERTICES_PER_RAY, cols), dtype=wp.float32, device=device)
    rays.samples = wp.empty((spec.profile_samples + 1, _SAMPLE_FIELDS, cols), dtype=wp.float32, device=device)
    # Recorded once, replayed per chunk with its start and size: CPU chunks are small, and packing every
    # argument at each launch would show.
    launches = [  # (threads per grasp, kernel, inputs)
        (1, _centre_kernel, [field, pad, points, approach, 0, poses]),
        (spec.rays, _sample_kernel, [field, pad, approach, dirs, 0, chunk, poses, rays]),
        (spec.rays, _first_walk_kernel, [chunk, pad, poses, rays]),
        (1, _face_kernel, [pad, chunk, spec.rays, poses, rays]),
        (spec.rays, _second_walk_kernel, [chunk, pad, poses, rays]),
        (1, _sum_kernel, [pad, approach, dirs, 0, chunk, force, poses, rays, out]),
    ]
    recorded = []
    for per, kernel, args in launches:
        names = {arg.label for arg in kernel.adj.args}
        recorded.append((per, "start" in names, "count" in names, wp.launch(kernel, dim=chunk * per, inputs=args, device=device, record_cmd=True, block_dim=SPLIT_BLOCK_DIM)))
    for start in range(0, n, chunk):
        count = min(chunk, n - start)
        for per, has_start, has_count, cmd in recorded:
            if has_start:
                cmd.set_param_by_name("start", start)
            if count != chunk:
                cmd.set_dim(count * per)
                if has_count:
                    cmd.set_param_by_name("count", count)
            cmd.launch()


# ---- The fused launch: one thread per grasp walks all its rays and joins them as it goes. ----


@wp.func
def _grasp_pass(
    f: FieldArrays,
    pad: _Pad,
    o: wp.vec3,
    a: wp.vec3,
    x: wp.vec3,
    y: wp.vec3,
    dirs: wp.array(dtype=wp.vec2),
    centre_owner: int,
    lift: float,
    target: int,
    reached: int,
    chains: wp.array3d(dtype=wp.float32),
    th: int,
    threads: int,
    samples: wp.array3d(dtype=wp.float32),
    sampled: wp.array(dtype=wp.int32),
    mode: int,
):
    """Every ray's chain and the triangles between them, for one face level and target: the force sums,
    the lowest contact vertex, and the first touch and seal lip over all rays (see `_walk_ray`). Thread th
    keeps three chains in columns s T + th (T threads): the first ray's in slot 0, the previous and the
    current ray's taking turns in slots 1 and 2; ray j's samples are in column j T + th (see `_cached_step`)."""
    acc = _zero_sums()
    low = float(0.0)
    rays = dirs.shape[0]
    c0 = dirs[0][0]
    s0 = dirs[0][1]
    n_first, f_first, e_first, head_max, head_owner, lip_ok = _walk_ray(f, pad, o, a, c0 * x + s0 * y, centre_owner, lift, target, reached, chains, th, samples, sampled, th, mode)
    low = wp.min(low, _lowest(chains, th, n_first, f_first))
    prev = th
    n_prev = n_first
    f_prev = f_first
    e_prev = e_first
    c_prev = c0
    s_prev = s0
    for j in range(1, rays):
        c = dirs[j][0]
        s = dirs[j][1]
        cur = (1 + j % 2) * threads + th
        n_cur, f_cur, e_cur, hm, ho, lip = _walk_ray(f, pad, o, a, c * x + s * y, centre_owner, lift, target, reached, chains, cur, samples, sampled, j * threads + th, mode)
        low = wp.min(low, _lowest(chains, cur, n_cur, f_cur))
        if hm > head_max:
            head_max = hm
            head_owner = ho
        lip_ok = lip_ok * lip
        if target >= 1:
            acc = _join(acc, pad, chains, prev, n_prev, f_prev, e_prev, c_prev, s_prev, cur, n_cur, f_cur, e_cur, c, s)
        prev = cur
        n_prev = n_cur
        f_prev = f_cur
        e_prev = e_cur
        c_prev = c
        s_prev = s
    if target >= 1:
        acc = _join(acc, pad, chains, prev, n_prev, f_prev, e_prev, c_prev, s_prev, th, n_first, f_first, e_first, c0, s0)
    return acc, low, head_max, head_owner, lip_ok


@wp.kernel
def _grasp_kernel(
    f: FieldArrays,
    pad: _Pad,
    points: wp.array(dtype=wp.vec3),
    approach: wp.array(dtype=wp.vec3),
    dirs: wp.array(dtype=wp.vec2),
    force: _Force,
    out: _Outputs,
    chains: wp.array3d(dtype=wp.float32),
    samples: wp.array3d(dtype=wp.float32),
    sampled: wp.array(dtype=wp.int32),
    keep: int,
):
    # Fewer threads than grasps on big batches: thread th takes grasps th, th + T, th + 2T, ...
    th = wp.tid()
    threads = chains.shape[2] // _CHAIN_SLOTS
    for g in range(th, points.shape[0], threads):
        a = approach[g]
        x = _frame_x(a)
        y = wp.vec3(a[1] * x[2] - a[2] * x[1], a[2] * x[0] - a[0] * x[2], a[0] * x[1] - a[1] * x[0])
        t0, centre_owner = _surface(f, points[g], a, 0.0, pad.r_step)
        o = points[g] + t0 * a
        # The first touch (the highest sample under the head over all rays, the first in ray order) gives the
        # face level and the target, so the chains are walked once, from that face, reading those samples back.
        head_max = float(0.0)
        head_owner = centre_owner
        lip_ok = int(1)
        for j in range(dirs.shape[0]):
            hm, ho, lip = _head_scan(f, pad, o, a, dirs[j][0] * x + dirs[j][1] * y, centre_owner, samples, sampled, j * threads + th, keep)
            if hm > head_max:
                head_max = hm
                head_owner = ho
            lip_ok = lip_ok * lip
        # the face reaches O if the first touch is within δ_c of it, else it rests on the first touch
        reached = int(head_max <= pad.conform)
        lift = float(0.0)
        target = centre_owner
        if reached == 0:
            lift = head_max
            target = head_owner
        acc, low, hm2, ho2, lip2 = _grasp_pass(f, pad, o, a, x, y, dirs, centre_owner, lift, target, reached, chains, th, threads, samples, sampled, _HEAD * keep)
        _write(out, g, force, acc, low, a, x, y, o, target, reached, lip_ok, lift)


# Threads of the fused launch. The CPU runs a launch's threads one after another, so one thread whose chains
# stay in cache is best there; on CUDA (before the split layout) more threads hid more latency.
CPU_THREADS = 1
CUDA_THREADS = 262_144


def _launch_fused(
    field: FieldArrays, pad: _Pad, points: wp.array, approach: wp.array, dirs: wp.array, force: _Force, out: _Outputs, spec: ChameleonSpec, device: str, threads: int
) -> None:
    """The fused launch: `threads` threads in a grid-stride loop over the grasps."""
    n = points.shape[0]
    cpu = wp.get_device(device).is_cpu
    threads = min(n, threads)
    chains = wp.empty((2, MAX_VERTICES_PER_RAY, _CHAIN_SLOTS * threads), dtype=wp.float32, device=device)
    keep = int(cpu)
    cols = spec.rays * threads if keep else 1
    samples = wp.empty((spec.profile_samples + 1 if keep else 1, _SAMPLE_FIELDS, cols), dtype=wp.float32, device=device)
    sampled = wp.empty(cols, dtype=wp.int32, device=device)
    wp.launch(_grasp_kernel, dim=threads, inputs=[field, pad, points, approach, dirs, force, out, chains, samples, sampled, keep], device=device)


def _check_poses(points: np.ndarray, approach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = np.ascontiguousarray(points, dtype=np.float32)
    approach = np.ascontiguousarray(approach, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3 or approach.shape != points.shape:
        raise ValueError(f"points and approach must both be (G, 3), got {points.shape} and {approach.shape}")
    if not (np.isfinite(points).all() and np.isfinite(approach).all()):
        raise ValueError("points and approach must be finite")
    # the lengths from a sum of products: np.linalg.norm along rows took 16.3 ms a million poses here, this 6.8
    if len(approach) and (np.abs(np.sqrt(np.einsum("ij,ij->i", approach, approach)) - 1.0).max() > 1e-4 or approach[:, 2].min() <= 0):
        raise ValueError("approach axes must be unit vectors pointing up (a_z > 0)")
    return points, approach


def _pad_struct(spec: ChameleonSpec) -> _Pad:
    pad = _Pad()
    pad.r_head = spec.head_radius_m
    pad.r_rim = spec.bottom_radius_m
    pad.height = spec.pad_height_m
    pad.max_depth = spec.max_depth_m
    pad.pad_length = spec.pad_length_m
    pad.d_step = spec.distance_step_m
    pad.r_step = spec.profile_step_m
    pad.samples = spec.profile_samples
    pad.conform = spec.conform_m
    pad.seal_lip = spec.seal_lip_m
    pad.head_limit = float(np.float32(np.float32(spec.head_radius_m) + np.float32(RADIUS_SLACK_M)))
    pad.lip_limit = float(np.float32(np.float32(spec.seal_lip_m) + np.float32(RADIUS_SLACK_M)))
    pad.jump = float(np.float32(JUMP_SLOPE) * np.float32(spec.profile_step_m))
    pad.cap_limit = float(np.float32(np.float32(spec.head_radius_m) + np.float32(CAP_ARC_SLACK_M)))
    return pad


def _force_struct(spec: ChameleonSpec) -> _Force:
    force = _Force()
    force.p_air = spec.p_air_pa
    force.p_in = spec.p_in_pa
    force.mu = spec.friction
    force.airtight = int(spec.airtight)
    force.max_force = spec.max_force_n
    return force


# `_Outputs`' arrays and their dtypes: allocated per call, and put back in the caller's order after a spatial order
_OUTPUT_DTYPES = {"vac": float, "wrap": float, "infl": float, "fz": float, "q": float, "dir": wp.vec3, "step": float, "sealed": wp.int32,
                  "area": float, "target": wp.int32, "point": wp.vec3, "reached": wp.int32, "lift": float}


def _struct_of_arrays(struct, count: int, device: str, **dtypes):
    """`struct` with a new (count,) array of each named dtype (contents undefined)."""
    for name, dtype in dtypes.items():
        setattr(struct, name, wp.empty(count, dtype=dtype, device=device))
    return struct


def evaluate_grasps(
    heightfield: HeightField,
    points: np.ndarray,
    approach: np.ndarray,
    spec: ChameleonSpec,
    device: str = "cpu",
    layout: Layout | None = None,
    chunk: int | None = None,
    order: Order | None = None,
) -> GraspForces:
    """Evaluate chameleon grasps at world poses over a height field.

    Parameters
    ----------
    heightfield : the scene's top surface, owners and walls (`biggrasp.render.render_heightfield`).
    points : (G, 3) world grasp points P, metres.
    approach : (G, 3) unit approach axes a, world frame, a_z > 0 (the pad moves along -a).
    spec : gripper and model parameters.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.
    layout : ``"split"`` (threads per grasp and ray walk the chains, threads per grasp join them) or
        ``"fused"`` (a thread per grasp does all); None picks the device's `DEFAULT_LAYOUT`. Both give
        the same results bit for bit.
    chunk : grasps per launch: of a chunk of the split layout, or threads of the fused one; None picks
        the device's (CPU_CHUNK / `cuda_chunk`, CPU_THREADS / CUDA_THREADS). The results do not depend on it.
    order : ``"given"`` (the grasps computed in the order given) or ``"spatial"`` (in the Z-order of their
        points on the height field's grid, `biggrasp.grasp_order`, the results put back in the order given);
        None picks the device's `DEFAULT_ORDER`. The results do not depend on it.
    """
    points, approach = _check_poses(points, approach)
    wp.init()
    if layout is None:
        layout = DEFAULT_LAYOUT["cpu" if wp.get_device(device).is_cpu else "cuda"]
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if chunk is not None and chunk < 1:
        raise ValueError(f"chunk must be at least 1, got {chunk}")
    if order is None:
        order = DEFAULT_ORDER["cpu" if wp.get_device(device).is_cpu else "cuda"]
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    n = len(points)
    out = _struct_of_arrays(_Outputs(), n, device, **_OUTPUT_DTYPES)
    if n:
        field = heightfield.kernel_arrays(device)
        pad = _pad_struct(spec)
        force = _force_struct(spec)
        wp_points = wp.array(points, dtype=wp.vec3, device=device)
        wp_approach = wp.array(approach, dtype=wp.vec3, device=device)
        dirs = wp.array(ray_directions(spec.rays, spec.rotation_step_rad), dtype=wp.vec2, device=device)
        cpu = wp.get_device(device).is_cpu
        sorted_by = None
        if order == "spatial":
            sorted_by = spatial_order(wp_points, heightfield.origin_xy, heightfield.cell_m, heightfield.height.shape)
            wp_points, wp_approach = gather(wp_points, sorted_by), gather(wp_approach, sorted_by)
        if layout == "fused":
            _launch_fused(field, pad, wp_points, wp_approach, dirs, force, out, spec, device, chunk or (CPU_THREADS if cpu else CUDA_THREADS))
        else:
            _launch_split(field, pad, wp_points, wp_approach, dirs, force, out, spec, device, chunk or (CPU_CHUNK if cpu else cuda_chunk(spec, device)))
        if sorted_by is not None:
            for name in _OUTPUT_DTYPES:
                setattr(out, name, scatter(getattr(out, name), sorted_by))
    return GraspForces(
        force_vac_n=out.vac.numpy(),
        force_wrap_n=out.wrap.numpy(),
        force_infl_n=out.infl.numpy(),
        force_z_n=out.fz.numpy(),
        quality=out.q.numpy(),
        direction=out.dir.numpy(),
        step_m=out.step.numpy(),
        sealed=out.sealed.numpy().astype(bool),
        contact_area_m2=out.area.numpy(),
        target=out.target.numpy(),
        grasp_point=out.point.numpy(),
        approach=approach.copy(),
        reached=out.reached.numpy().astype(bool),
        lift_m=out.lift.numpy(),
    )
