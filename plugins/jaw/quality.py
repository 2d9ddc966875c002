"""The wrench resistance of every jaw grasp in one Warp kernel, on the device where the grasps were found.

A label scores every yaw of every pixel (18 poses a pixel) to keep each pixel's best. On the host that was
`biggrasp.quality.wrench_resistance` over the `GraspResults` of all of them: a (G, 20) limit table, a
(G, 13, 6) load table and a (G, 13, 20) ratio table in NumPy, with the results' assembly most of the host work of
a label, which a GPU running the grasp kernel did not shorten. Here one thread computes the same numbers for one grasp from the grasp kernel's outputs, still on
the device: its wrench polytope (`model.jaw_wrench_rows`, the limits shifted by `model.squeeze_offsets`, the
torques scaled as `model.jaw_results` scales them), the weight and disturbance loads of `biggrasp.wrench.load_wrenches`
in its frame about the contacts' midpoint, the margin of `biggrasp.wrench.wrench_margins`, and
max(0, 1 - 1 / margin), in float64 in the NumPy code's order, rounded to float32 as `wrench_resistance`
returns it. Its twin is that NumPy path itself (tests compare them).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.device_poses import PoseArrays, YawPoseArrays, no_poses, no_yaw_poses, yaw_frame
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.wrench import MAX_MARGIN, STANDARD_GRAVITY_M_S2, DisturbanceConfig

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

_G = wp.constant(wp.float64(STANDARD_GRAVITY_M_S2))
_MAX_MARGIN = wp.constant(wp.float64(MAX_MARGIN))


@dataclass(frozen=True)
class ObjectLoads:
    """What the loads of a grasp's target come from, by object id.

    Attributes
    ----------
    mass_kg : (M,) float64, object k's mass at index k, kg (0 for ids without a mass: no load, quality 0).
    centre_m : (M, 3) float64, object k's world mass centre, metres.
    disturbances : the disturbance set added to the weight.
    """

    mass_kg: np.ndarray
    centre_m: np.ndarray
    disturbances: DisturbanceConfig

    @classmethod
    def of(cls, masses_kg: Mapping[int, float], centres_m: Mapping[int, np.ndarray], disturbances: DisturbanceConfig | None = None) -> "ObjectLoads":
        """From `QualityContext`'s maps: object id -> mass (kg) and -> (3,) mass centre (m)."""
        size = max((int(k) for k in masses_kg), default=0) + 1
        mass = np.zeros(size, dtype=np.float64)
        centre = np.zeros((size, 3), dtype=np.float64)
        for oid, m in masses_kg.items():
            if int(oid) >= 1:
                mass[int(oid)] = m
                centre[int(oid)] = np.asarray(centres_m[int(oid)], dtype=np.float64)
        return cls(mass, centre, disturbances or DisturbanceConfig())


@wp.struct
class _Polytope:
    two_force: wp.float64  # 2 F, the squeeze offsets' factor
    torsion_scale: wp.float64  # 1 / r_t
    force_fraction: wp.float64
    lever: wp.float64


@wp.func
def _in_frame(r: wp.mat33d, v: wp.vec3d, i: int):
    """Component i of world vector v in the frame whose columns r holds (einsum "gji,gj->gi")."""
    return r[0, i] * v[0] + r[1, i] * v[1] + r[2, i] * v[2]


@wp.func
def _quality(
    r: wp.mat33d,
    t: int,
    fail: int,
    width: float,
    offset: float,
    centre: wp.vec3,
    mass: wp.array(dtype=wp.float64),
    mass_centre: wp.array(dtype=wp.vec3d),
    rows: wp.array2d(dtype=wp.float64),
    limit: wp.array(dtype=wp.float64),
    shift_row: wp.array(dtype=wp.float64),
    jaw: _Polytope,
):
    """The wrench resistance of one grasp in frame r (module docstring)."""
    # engaged: an antipodal grasp on an object with a weight (`wrench_resistance`'s float32 weight > 0)
    if fail != 0 or t < 1 or t >= mass.shape[0]:
        return wp.float32(0.0)
    m = mass[t]
    weight = m * _G
    if wp.float32(weight) <= wp.float32(0.0):
        return wp.float32(0.0)
    w64 = wp.float64(width)
    floor_w = wp.max(w64, wp.float64(1e-4))
    shift = jaw.two_force * wp.float64(offset) / floor_w
    k_rows = rows.shape[0]
    for k in range(k_rows):
        if shift * shift_row[k] + limit[k] < wp.float64(0.0):
            return wp.float32(0.0)  # the polytope does not hold the zero wrench: margin 0
    scale_t = wp.float64(1.0) / (floor_w / wp.float64(2.0))
    c = wp.vec3d(centre)
    lever = mass_centre[t] - c
    f_d = jaw.force_fraction * weight
    t_d = f_d * jaw.lever
    zero = wp.float64(0.0)
    best = _MAX_MARGIN
    for d in range(13):
        df = wp.vec3d(zero, zero, zero)
        dt = wp.vec3d(zero, zero, zero)
        if d >= 1 and d <= 6:
            sign = wp.float64(1.0) - wp.float64(2.0) * wp.float64((d - 1) % 2)
            df[(d - 1) // 2] = sign * f_d
        if d >= 7:
            sign = wp.float64(1.0) - wp.float64(2.0) * wp.float64((d - 7) % 2)
            dt[(d - 7) // 2] = sign * t_d
        F = wp.vec3d(zero + df[0], zero + df[1], -weight + df[2])
        T = wp.vec3d(lever[1] * F[2] - lever[2] * F[1], lever[2] * F[0] - lever[0] * F[2], lever[0] * F[1] - lever[1] * F[0]) + dt
        nF = -F
        nT = -T
        u0 = _in_frame(r, nF, 0)
        u1 = _in_frame(r, nF, 1)
        u2 = _in_frame(r, nF, 2)
        u3 = _in_frame(r, nT, 0) * jaw.torsion_scale
        u4 = _in_frame(r, nT, 1) * scale_t
        u5 = _in_frame(r, nT, 2) * scale_t
        for k in range(k_rows):
            den = rows[k, 0] * u0 + rows[k, 1] * u1 + rows[k, 2] * u2 + rows[k, 3] * u3 + rows[k, 4] * u4 + rows[k, 5] * u5
            if den > wp.float64(1e-12):
                best = wp.min(best, (shift * shift_row[k] + limit[k]) / den)
    if best > zero:
        return wp.float32(wp.min(wp.max(wp.float64(1.0) - wp.float64(1.0) / wp.max(best, wp.float64(1e-300)), zero), wp.float64(1.0)))
    return wp.float32(0.0)


@wp.kernel
def _jaw_quality_kernel(
    poses: PoseArrays,
    yaw_poses: YawPoseArrays,
    yawed: int,
    target: wp.array(dtype=wp.int32),
    failure: wp.array(dtype=wp.int32),
    width: wp.array(dtype=float),
    offset: wp.array(dtype=float),
    centre: wp.array(dtype=wp.vec3),
    mass: wp.array(dtype=wp.float64),
    mass_centre: wp.array(dtype=wp.vec3d),
    rows: wp.array2d(dtype=wp.float64),
    limit: wp.array(dtype=wp.float64),
    shift_row: wp.array(dtype=wp.float64),
    jaw: _Polytope,
    out: wp.array(dtype=float),
):
    g = wp.tid()
    # the grasp frames as given (yawed 0), or every point's frame turned by every yaw (yawed 1; `poses` then empty)
    r = wp.mat33d()
    if yawed == 1:
        r = yaw_frame(yaw_poses, g)
    else:
        r = poses.rotation[g]
    out[g] = _quality(r, target[g], failure[g], width[g], offset[g], centre[g], mass, mass_centre, rows, limit, shift_row, jaw)


def launch_jaw_quality(poses: PoseArrays | YawPoseArrays, target: wp.array, failure: wp.array, width: wp.array, offset: wp.array, centre: wp.array,
                       spec: JawSpec, loads: ObjectLoads, device: str) -> wp.array:
    """The wrench resistance (G,) float32 of G grasps whose poses and kernel outputs are on `device` (module docstring).

    Parameters
    ----------
    poses : the poses the grasp kernel read (their rotations, or their points' frames turned by their yaws: the
        grasp frames).
    target, failure : (G,) int32; width, offset : (G,) float32, metres; centre : (G,) vec3, world, metres: the grasp
        kernel's outputs (`kernel.JawGrasps`).
    spec : the jaw's parameters (μ, F, r_t).
    loads : the objects' masses and mass centres, and the disturbance set.
    device : the Warp device all of them are on.
    """
    from biggrasp.plugins.jaw.model import jaw_wrench_rows, squeeze_rows

    n = target.shape[0]
    yawed = isinstance(poses, YawPoseArrays.instance_type)
    count = poses.frame.shape[0] * poses.cos.shape[0] if yawed else poses.rotation.shape[0]
    arrays = (poses.frame if yawed else poses.rotation, target, failure, width, offset, centre)
    if count != n or any(a.shape[0] != n for a in arrays[1:]) or any(str(a.device) != str(wp.get_device(device)) for a in arrays):
        raise ValueError(f"the poses and grasp outputs must be {n} long and on {device}")
    if loads.mass_kg.ndim != 1 or loads.centre_m.shape != (len(loads.mass_kg), 3):
        raise ValueError(f"loads must be (M,) masses and (M, 3) centres, got {loads.mass_kg.shape} and {loads.centre_m.shape}")
    out = wp.empty(n, dtype=float, device=device)
    if not n:
        return out
    A, limit = jaw_wrench_rows(spec)
    jaw = _Polytope()
    jaw.two_force = 2.0 * spec.grip_force_n
    jaw.torsion_scale = 1.0 / max(spec.torsion_radius_m, 1e-6)
    jaw.force_fraction = loads.disturbances.force_fraction
    jaw.lever = loads.disturbances.lever_m

    def f64(a, dtype=wp.float64):
        return wp.array(np.ascontiguousarray(a, dtype=np.float64), dtype=dtype, device=device)

    given, each_yaw = (no_poses(device), poses) if yawed else (poses, no_yaw_poses(device))
    wp.launch(
        _jaw_quality_kernel,
        dim=n,
        inputs=[given, each_yaw, int(yawed), target, failure, width, offset, centre, f64(loads.mass_kg), f64(loads.centre_m, wp.vec3d),
                f64(A), f64(limit), f64(squeeze_rows(A, limit)), jaw],
        outputs=[out],
        device=device,
    )
    return out
