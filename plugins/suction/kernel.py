"""The suction cup's seal as one Warp kernel (docs/grippers/suction.md); `reference.py` is its NumPy twin.

One thread evaluates one grasp pose: it finds the surface under the cup's centre and under each lip vertex
along the approach axis, keeps the n lip vertices in registers, then checks the springs' strain, the cone
against the scene and the surface inside the lip for holes. The thread reads its pose as given (float64)
and checks it (`biggrasp.device_poses`), so the launcher makes no pass over the poses on the host. The same
source runs on ``cpu`` and ``cuda``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.device_poses import PoseArrays, read_pose, upload_poses
from biggrasp.plugins.suction.rules import COLLISION, HOLE, MAX_STRAIN, NO_TARGET, RING_OFF_TARGET, STRAIN, ring_directions
from biggrasp.plugins.suction.spec import MAX_PERIMETER_VERTICES, SuctionSpec
from biggrasp.render.heightfield import FieldArrays, HeightField, sample_field
from biggrasp.render.lines import line_surface
from biggrasp.stage_times import StageTimes, lap

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

_ring = wp.types.vector(length=MAX_PERIMETER_VERTICES, dtype=wp.float32)
_NO_TARGET = wp.constant(NO_TARGET)
_RING_OFF = wp.constant(RING_OFF_TARGET)
_STRAIN = wp.constant(STRAIN)
_COLLISION = wp.constant(COLLISION)
_HOLE = wp.constant(HOLE)
_MAX_STRAIN = wp.constant(MAX_STRAIN)


@dataclass(frozen=True)
class CupSeals:
    """What the kernel finds for G grasps.

    Attributes
    ----------
    sealed : (G,) bool, the lip seals on the target.
    target : (G,) int32, the owner under the cup's centre: k >= 1 object k, 0 table, -1 nothing.
    centre : (G, 3) float32, world point where the approach line through the pose meets the surface, metres.
    strain : (G,) float32, the largest spring strain |l - l0| / l0 (clipped at 10).
    failure : (G,) int32, bits of `rules` saying why the cup does not seal (0 when it does).
    """

    sealed: np.ndarray
    target: np.ndarray
    centre: np.ndarray
    strain: np.ndarray
    failure: np.ndarray


@wp.struct
class _Cup:
    radius: float
    height: float
    n: int
    strain_limit: float
    rest_perimeter: float
    rest_flexion: float
    rest_cone: float
    dt: float
    steps: int
    bisections: int
    cone_samples: int
    interior_samples: int
    hole_depth: float
    clearance: float


@wp.func
def _strain(dx: float, dy: float, dz: float, rest: float) -> float:
    return wp.abs(wp.sqrt(dx * dx + dy * dy + dz * dz) - rest) / rest


@wp.kernel
def _cup_kernel(
    f: FieldArrays,
    cup: _Cup,
    poses: PoseArrays,
    dirs: wp.array(dtype=wp.vec2),
    out_target: wp.array(dtype=wp.int32),
    out_centre: wp.array(dtype=wp.vec3),
    out_strain: wp.array(dtype=float),
    out_failure: wp.array(dtype=wp.int32),
):
    g = wp.tid()
    p, x, y, a, ok = read_pose(poses, g)
    if ok == 0:
        return
    t0, o0, found0 = line_surface(f, p, a, cup.dt, cup.steps, cup.steps, cup.bisections)
    c = p + t0 * a
    target = o0
    if found0 == 0:
        target = -1
    failure = int(0)
    if target < 1:
        failure = failure | _NO_TARGET
    vx = _ring()
    vy = _ring()
    vz = _ring()
    n = cup.n
    for i in range(n):
        q = c + cup.radius * (dirs[i][0] * x + dirs[i][1] * y)
        ti, oi, fi = line_surface(f, q, a, cup.dt, cup.steps, cup.steps, cup.bisections)
        v = q + ti * a
        vx[i] = v[0]
        vy[i] = v[1]
        vz[i] = v[2]
        if fi == 0 or oi != target:
            failure = failure | _RING_OFF
    apex = c + cup.height * a
    worst = float(0.0)
    for i in range(n):
        j = (i + 1) % n
        k = (i + 2) % n
        worst = wp.max(worst, _strain(vx[j] - vx[i], vy[j] - vy[i], vz[j] - vz[i], cup.rest_perimeter))
        worst = wp.max(worst, _strain(vx[k] - vx[i], vy[k] - vy[i], vz[k] - vz[i], cup.rest_flexion))
        worst = wp.max(worst, _strain(vx[i] - apex[0], vy[i] - apex[1], vz[i] - apex[2], cup.rest_cone))
    if worst > cup.strain_limit:
        failure = failure | _STRAIN
    # The cone's faces: points on the lines from the apex to each lip vertex and to each lip chord's middle.
    for i in range(n):
        j = (i + 1) % n
        for side in range(2):
            ex = vx[i]
            ey = vy[i]
            ez = vz[i]
            if side == 1:
                ex = (vx[i] + vx[j]) * 0.5
                ey = (vy[i] + vy[j]) * 0.5
                ez = (vz[i] + vz[j]) * 0.5
            for s in range(1, cup.cone_samples + 1):
                lam = float(s) / float(cup.cone_samples + 1)
                px = apex[0] + lam * (ex - apex[0])
                py = apex[1] + lam * (ey - apex[1])
                pz = apex[2] + lam * (ez - apex[2])
                h, o = sample_field(f, px, py)
                if pz < h - cup.clearance:
                    failure = failure | _COLLISION
    # The surface inside the lip: on the line from the centre to each lip vertex, vertically below it.
    for i in range(n):
        for s in range(1, cup.interior_samples + 1):
            lam = float(s) / float(cup.interior_samples + 1)
            px = c[0] + lam * (vx[i] - c[0])
            py = c[1] + lam * (vy[i] - c[1])
            pz = c[2] + lam * (vz[i] - c[2])
            h, o = sample_field(f, px, py)
            if h < pz - cup.hole_depth or o != target:
                failure = failure | _HOLE
    out_target[g] = target
    out_centre[g] = c
    out_strain[g] = wp.min(worst, _MAX_STRAIN)
    out_failure[g] = failure


def cup_struct(spec: SuctionSpec) -> _Cup:
    cup = _Cup()
    cup.radius = spec.cup_radius_m
    cup.height = spec.cone_height_m
    cup.n = spec.perimeter_vertices
    cup.strain_limit = spec.strain_limit
    cup.rest_perimeter = spec.perimeter_rest_m
    cup.rest_flexion = spec.flexion_rest_m
    cup.rest_cone = spec.cone_rest_m
    cup.dt = spec.line_step_m
    cup.steps = spec.line_steps
    cup.bisections = spec.line_bisections
    cup.cone_samples = spec.cone_samples
    cup.interior_samples = spec.interior_samples
    cup.hole_depth = spec.hole_depth_m
    cup.clearance = spec.collision_clearance_m
    return cup


def evaluate_cups(heightfield: HeightField, points: np.ndarray, rotation: np.ndarray, spec: SuctionSpec, device: str = "cpu",
                  stages: StageTimes | None = None) -> CupSeals:
    """Evaluate suction grasps at world poses over a height field.

    Parameters
    ----------
    heightfield : the scene's top surface, owners and walls (`biggrasp.render.render_heightfield`).
    points : (G, 3) world grasp points, metres (float64 arrays, as `GraspPoses` holds them, are read in place).
    rotation : (G, 3, 3) grasp frames (columns x, y and the unit approach axis a, a_z > 0; the cup moves along -a).
    spec : cup and model parameters.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.
    stages : when given, the call's wall time split into its stages (`biggrasp.stage_times`).

    Raises ValueError for poses of the wrong shape, not finite or pointing down (the kernel checks the
    values and reports the first bad pose).
    """
    wp.init()
    poses = upload_poses(points, rotation, device)
    lap(stages, "poses in")
    n = poses.count
    target = wp.empty(n, dtype=wp.int32, device=device)
    centre = wp.empty(n, dtype=wp.vec3, device=device)
    strain = wp.empty(n, dtype=float, device=device)
    failure = wp.empty(n, dtype=wp.int32, device=device)
    lap(stages, "outputs")
    if n:
        inputs = [heightfield.kernel_arrays(device), cup_struct(spec), poses.arrays,
                  wp.array(ring_directions(spec.perimeter_vertices), dtype=wp.vec2, device=device)]
        lap(stages, "field in")
        wp.launch(_cup_kernel, dim=n, inputs=inputs, outputs=[target, centre, strain, failure], device=device)
        lap(stages, "kernel")
    poses.check()
    fail = failure.numpy()
    seals = CupSeals(sealed=fail == 0, target=target.numpy(), centre=centre.numpy(), strain=strain.numpy(), failure=fail)
    lap(stages, "results out")
    return seals
