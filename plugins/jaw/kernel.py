"""The parallel jaw's grasps as one Warp kernel (docs/grippers/jaw.md); `reference.py` is its NumPy twin.

One thread evaluates one grasp pose (a pixel's point, an approach axis and a yaw). Heights are taken along
the approach axis in the grasp frame (x the closing axis, y across the fingers): the open fingers' footprints
fix how deep the fingertips go, the region between them must stay below the palm, each finger then closes
on `width_samples` lines across its width until the surface rises above its tip, and the two contacts must
be antipodal within the friction cone. The thread reads its pose as given (float64) and checks it
(`biggrasp.device_poses`), so the launcher makes no pass over the poses on the host. `evaluate_jaw_yaws`
takes a label's poses as points, their yaw-0 frames and the yaws, and each thread turns its point's frame by its
yaw (the same float64 frame `biggrasp.grasps.yawed_frames` makes). The same source runs on ``cpu`` and ``cuda``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.device_poses import (DevicePoses, PoseArrays, YawPoseArrays, no_poses, no_yaw_poses, read_pose, read_yaw_pose, upload_poses,
                                   upload_yaw_poses)
from biggrasp.plugins.jaw.quality import ObjectLoads, launch_jaw_quality
from biggrasp.plugins.jaw.rules import FINGERS_BLOCKED, NO_CONTACT, NO_TARGET, NOT_ANTIPODAL, NOT_FOUND_M, OTHER_OBJECT, PALM, STEEP, width_offsets
from biggrasp.plugins.jaw.spec import MAX_WIDTH_SAMPLES, JawSpec
from biggrasp.render.heightfield import FieldArrays, HeightField
from biggrasp.render.lines import line_surface
from biggrasp.stage_times import StageTimes, lap

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

_NO_TARGET = wp.constant(NO_TARGET)
_BLOCKED = wp.constant(FINGERS_BLOCKED)
_PALM = wp.constant(PALM)
_NO_CONTACT = wp.constant(NO_CONTACT)
_OTHER = wp.constant(OTHER_OBJECT)
_NOT_ANTIPODAL = wp.constant(NOT_ANTIPODAL)
_NOT_FOUND = wp.constant(NOT_FOUND_M)
_STEEP = wp.constant(STEEP)
_lines = wp.types.vector(length=MAX_WIDTH_SAMPLES, dtype=wp.float32)


@dataclass(frozen=True)
class JawGrasps:
    """What the kernel finds for G grasp poses.

    Attributes
    ----------
    target : (G,) int32, the owner at the grasp point: k >= 1 object k, 0 table, -1 nothing.
    failure : (G,) int32, bits of `rules` saying why the grasp fails (0 for an antipodal grasp).
    width_m : (G,) float32, distance between the two contacts along the closing axis (0 without both).
    depth_m : (G,) float32, how far below the grasp point the fingertips go, along the approach.
    centre : (G, 3) float32, world point midway between the contacts at the fingertips' level (the grasp
        point where there are no two contacts).
    offset_m : (G,) float32, how far the +x finger's contact lies from the -x finger's across the fingers
        (along the frame's y axis; 0 for contacts facing each other, or without both).
    antipodal : (G,) float32, the smaller of the two contacts' cosines by the spec's `antipodal_test` (with
        'squeezed', between a contact normal and the closing axis once the object has turned; with
        'contact_line', between the line joining the contacts and a contact normal): 1 for contacts facing
        each other, antipodal where >= 1 / sqrt(1 + μ²).
    quality : (G,) float32 wrench resistance in [0, 1) (`quality.launch_jaw_quality`), or None where the call
        was given no object loads.
    """

    target: np.ndarray
    failure: np.ndarray
    width_m: np.ndarray
    depth_m: np.ndarray
    centre: np.ndarray
    antipodal: np.ndarray
    offset_m: np.ndarray
    quality: np.ndarray | None = None

    @property
    def graspable(self) -> np.ndarray:
        return self.failure == 0

    def take(self, index: np.ndarray) -> "JawGrasps":
        """The grasps `index` selects (an index or bool array)."""
        return JawGrasps(**{k: None if v is None else v[index] for k, v in vars(self).items()})


@wp.struct
class _Jaw:
    half_open: float
    finger_depth: float
    grasp_depth: float
    min_depth: float
    clearance: float
    close_step: float
    close_steps: int
    close_bisections: int
    slope_rise: float
    squeezed: int
    contact_tol: float
    cos_limit: float
    dt: float
    steps: int
    bisections: int


@wp.struct
class _JawOut:
    """The grasp kernel's outputs for G poses (`JawGrasps` less its quality), on one device."""

    target: wp.array(dtype=wp.int32)
    failure: wp.array(dtype=wp.int32)
    width: wp.array(dtype=float)
    depth: wp.array(dtype=float)
    centre: wp.array(dtype=wp.vec3)
    antipodal: wp.array(dtype=float)
    offset: wp.array(dtype=float)


def _jaw_out(n: int, device: str) -> _JawOut:
    out = _JawOut()
    out.target = wp.empty(n, dtype=wp.int32, device=device)
    out.failure = wp.empty(n, dtype=wp.int32, device=device)
    out.width = wp.empty(n, dtype=float, device=device)
    out.depth = wp.empty(n, dtype=float, device=device)
    out.centre = wp.empty(n, dtype=wp.vec3, device=device)
    out.antipodal = wp.empty(n, dtype=float, device=device)
    out.offset = wp.empty(n, dtype=float, device=device)
    return out


@wp.func
def _height(f: FieldArrays, jaw: _Jaw, o: wp.vec3, x: wp.vec3, y: wp.vec3, a: wp.vec3, u: float, w: float):
    """Height along a above the grasp plane of the surface at (u, w) of the grasp frame, and its owner."""
    q = o + u * x + w * y
    t, own, found = line_surface(f, q, a, jaw.dt, jaw.steps, jaw.steps, jaw.bisections)
    if found == 0:
        return _NOT_FOUND, -1
    return t, own


@wp.func
def _close(f: FieldArrays, jaw: _Jaw, o: wp.vec3, x: wp.vec3, y: wp.vec3, a: wp.vec3, sigma: float, w: float, level: float):
    """A finger on side sigma closing on the line at w with its tip at `level`: (distance of the contact from
    the centre, its owner, 1) or (0, -1, 0) when it reaches the centre untouched."""
    prev = jaw.half_open
    for k in range(1, jaw.close_steps + 1):
        u = wp.max(jaw.half_open - float(k) * jaw.close_step, 0.0)
        h, own = _height(f, jaw, o, x, y, a, sigma * u, w)
        if h > level:
            blocked = u
            clear = prev
            owner = own
            for _b in range(jaw.close_bisections):
                mid = (blocked + clear) * 0.5
                hm, om = _height(f, jaw, o, x, y, a, sigma * mid, w)
                if hm > level:
                    blocked = mid
                    owner = om
                else:
                    clear = mid
            return (blocked + clear) * 0.5, owner, 1
        prev = u
    return 0.0, -1, 0


@wp.func
def _half_turn(a: float, b: float):
    """tan((atan a + atan b) / 2) without trigonometry (the half-angle tangent sin / (1 + cos)), so that the
    NumPy reference rounds the same."""
    root = wp.sqrt((1.0 + a * a) * (1.0 + b * b))
    return (a + b) / (root + 1.0 - a * b)


@wp.func
def _edge_turn(reach: _lines, owner: _lines, width_w: wp.array(dtype=float), jb: int, nw: int, ob: float):
    """The slope across the finger, d(reach)/dw, of the face a finger touches at line jb: one-sided from the
    next line in where the contact is on an edge line of the finger (0 or nw - 1) and that line touches the same
    object; 0 otherwise (a contact inside the finger is the face's outermost point, whose normal is the closing axis)."""
    k = int(-1)
    if jb == 0:
        k = 1
    elif jb == nw - 1:
        k = nw - 2
    if k < 0:
        return 0.0
    if reach[k] < 0.0 or owner[k] != ob:
        return 0.0
    return (reach[jb] - reach[k]) / (width_w[jb] - width_w[k])


@wp.kernel
def _jaw_kernel(
    f: FieldArrays,
    jaw: _Jaw,
    poses: PoseArrays,
    yaw_poses: YawPoseArrays,
    yawed: int,
    width_w: wp.array(dtype=float),
    foot_u: wp.array(dtype=float),
    palm_u: wp.array(dtype=float),
    out: _JawOut,
):
    g = wp.tid()
    # the poses as given (yawed 0), or every yaw of every point (yawed 1; `poses` then holds none)
    p = wp.vec3()
    x = wp.vec3()
    y = wp.vec3()
    a = wp.vec3()
    ok = int(0)
    if yawed == 1:
        p, x, y, a, ok = read_yaw_pose(yaw_poses, g)
    else:
        p, x, y, a, ok = read_pose(poses, g)
    if ok == 0:
        return
    t0, o0, found0 = line_surface(f, p, a, jaw.dt, jaw.steps, jaw.steps, jaw.bisections)
    o = p + t0 * a
    target = o0
    if found0 == 0:
        target = -1
    failure = int(0)
    if target < 1:
        failure = failure | _NO_TARGET
    nw = width_w.shape[0]
    # The open fingers' footprints fix the fingertips' level.
    under = float(_NOT_FOUND)
    for side in range(2):
        sigma = 1.0 - 2.0 * float(side)
        for s in range(foot_u.shape[0]):
            for j in range(nw):
                h, own = _height(f, jaw, o, x, y, a, sigma * foot_u[s], width_w[j])
                under = wp.max(under, h)
    tip = wp.max(-jaw.grasp_depth, under + jaw.clearance)
    if tip > -jaw.min_depth:
        failure = failure | _BLOCKED
    width = float(0.0)
    antipodal = float(0.0)
    offset = float(0.0)
    centre = o
    if failure == 0:
        top = tip + jaw.finger_depth
        for k in range(palm_u.shape[0]):
            for j in range(nw):
                h, own = _height(f, jaw, o, x, y, a, palm_u[k], width_w[j])
                if h > top:
                    failure = failure | _PALM
        u_plus = float(0.0)
        u_minus = float(0.0)
        w_plus = float(0.0)
        w_minus = float(0.0)
        r_plus = float(0.0)
        r_minus = float(0.0)
        t_plus = float(0.0)
        t_minus = float(0.0)
        both = int(1)
        for side in range(2):
            sigma = 1.0 - 2.0 * float(side)
            best = float(-1.0)
            jb = int(-1)
            ob = int(-1)
            reach = _lines()
            owner = _lines()
            for j in range(nw):
                uc, oc, hit = _close(f, jaw, o, x, y, a, sigma, width_w[j], tip)
                reach[j] = -1.0
                owner[j] = float(oc)
                if hit == 1:
                    reach[j] = uc
                if hit == 1 and uc > best:
                    best = uc
                    jb = j
                    ob = oc
            ratio = float(_STEEP)
            turn = float(0.0)
            wb = float(0.0)
            if jb < 0:
                failure = failure | _NO_CONTACT
                both = 0
            else:
                # across the finger, the contact is the middle of the lines that touch within the contact's resolution
                total = float(0.0)
                count = float(0.0)
                for j in range(nw):
                    if reach[j] >= best - jaw.contact_tol:
                        total = total + width_w[j]
                        count = count + 1.0
                wb = total / count
                if ob != target:
                    failure = failure | _OTHER
                u2, o2, hit2 = _close(f, jaw, o, x, y, a, sigma, width_w[jb], tip + jaw.slope_rise)
                if hit2 == 1:
                    ratio = wp.max((best - u2) / jaw.slope_rise, 0.0)
                if jaw.squeezed == 1:
                    turn = _edge_turn(reach, owner, width_w, jb, nw, float(ob))
            if side == 0:
                u_plus = best
                w_plus = wb
                r_plus = ratio
                t_plus = turn
            else:
                u_minus = best
                w_minus = wb
                r_minus = ratio
                t_minus = turn
        if both == 1:
            du = u_plus + u_minus
            dw = w_plus - w_minus
            dist = wp.sqrt(du * du + dw * dw)
            if dist > 0.0:
                if jaw.squeezed == 1:
                    # the squeeze turns the object about the approach until its contacts face each other
                    # along the closing axis, each face turned by half their relative turn
                    half = _half_turn(t_plus, t_minus)
                    c_plus = 1.0 / wp.sqrt(1.0 + half * half + r_plus * r_plus)
                    c_minus = 1.0 / wp.sqrt(1.0 + half * half + r_minus * r_minus)
                else:
                    c_plus = du / (dist * wp.sqrt(1.0 + r_plus * r_plus))
                    c_minus = du / (dist * wp.sqrt(1.0 + r_minus * r_minus))
                antipodal = wp.min(c_plus, c_minus)
            if antipodal < jaw.cos_limit:
                failure = failure | _NOT_ANTIPODAL
            width = du
            offset = dw
            centre = o + ((u_plus - u_minus) * 0.5) * x + ((w_plus + w_minus) * 0.5) * y + tip * a
    out.target[g] = target
    out.failure[g] = failure
    out.width[g] = width
    out.depth[g] = -tip
    out.centre[g] = centre
    out.antipodal[g] = antipodal
    out.offset[g] = offset


def jaw_struct(spec: JawSpec) -> _Jaw:
    jaw = _Jaw()
    jaw.half_open = float(np.float32(0.5 * spec.max_opening_m))
    jaw.finger_depth = spec.finger_depth_m
    jaw.grasp_depth = spec.grasp_depth_m
    jaw.min_depth = spec.min_depth_m
    jaw.clearance = spec.clearance_m
    jaw.close_step = spec.close_step_m
    jaw.close_steps = spec.close_steps
    jaw.close_bisections = spec.close_bisections
    jaw.slope_rise = spec.slope_rise_m
    jaw.squeezed = int(spec.antipodal_test == "squeezed")
    jaw.contact_tol = float(np.float32(spec.contact_tolerance_m))
    jaw.cos_limit = float(np.float32(1.0 / np.sqrt(1.0 + spec.friction**2)))
    jaw.dt = spec.line_step_m
    jaw.steps = spec.line_steps
    jaw.bisections = spec.line_bisections
    return jaw


def sample_tables(spec: JawSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grasp-frame offsets both implementations sample, float32: across the finger width (J,), across the
    open fingers' thickness from the centre (S,), and along the closing axis between the fingers (P,)."""
    half, t = np.float32(0.5 * spec.max_opening_m), np.float32(spec.finger_thickness_m)
    s = np.arange(spec.footprint_samples, dtype=np.float32) / np.float32(spec.footprint_samples - 1)
    k = np.arange(spec.palm_samples, dtype=np.float32) / np.float32(spec.palm_samples - 1)
    return width_offsets(spec), (half + t * s).astype(np.float32), (-half + np.float32(2.0) * half * k).astype(np.float32)


def evaluate_jaws(heightfield: HeightField, points: np.ndarray, rotation: np.ndarray, spec: JawSpec, device: str = "cpu",
                  stages: StageTimes | None = None, loads: ObjectLoads | None = None) -> JawGrasps:
    """Evaluate jaw grasps at world poses over a height field.

    Parameters
    ----------
    heightfield : the scene's top surface, owners and walls (`biggrasp.render.render_heightfield`).
    points : (G, 3) world grasp points, metres (float64 arrays, as `GraspPoses` holds them, are read in place).
    rotation : (G, 3, 3) grasp frames: columns the closing axis x, y, and the unit approach axis a (a_z > 0;
        the gripper moves along -a).
    spec : gripper and model parameters.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.
    stages : when given, the call's wall time split into its stages (`biggrasp.stage_times`).
    loads : when given, the grasps' wrench resistance against these objects' loads is computed on `device` too
        (`JawGrasps.quality`, a second kernel on the first one's outputs; stage "quality").

    Raises ValueError for poses of the wrong shape, not finite or pointing down (the kernel checks the
    values and reports the first bad pose).
    """
    wp.init()
    poses = upload_poses(points, rotation, device)
    lap(stages, "poses in")
    return _launch(poses, heightfield, spec, device, stages, loads)[0]


def evaluate_jaw_yaws(heightfield: HeightField, points: np.ndarray, frames: np.ndarray, yaw_rad: np.ndarray, spec: JawSpec,
                      device: str = "cpu", stages: StageTimes | None = None, loads: ObjectLoads | None = None) -> JawGrasps:
    """`evaluate_jaws` of every yaw of every point, P K grasps point-major: the poses of
    ``GraspPoses.from_approach_yaws(points, axes, yaw_rad)``, made by the kernel's threads from the points' yaw-0
    frames (`biggrasp.device_poses.upload_yaw_poses`).

    Parameters
    ----------
    points : (P, 3) world grasp points, metres.
    frames : (P, 3, 3) their yaw-0 frames (`biggrasp.grasps.approach_frames` of their approach axes).
    yaw_rad : (K,) the yaws, radians.
    The rest as `evaluate_jaws`.
    """
    wp.init()
    poses = upload_yaw_poses(points, frames, yaw_rad, device)
    lap(stages, "poses in")
    return _launch(poses, heightfield, spec, device, stages, loads)[0]


@wp.kernel
def _best_yaw_kernel(
    yaws: int,
    quality: wp.array(dtype=float),
    grasps: _JawOut,
    out_angle: wp.array(dtype=wp.int32),
    out_quality: wp.array(dtype=float),
    out: _JawOut,
):
    p = wp.tid()
    best = p * yaws
    for j in range(1, yaws):
        if quality[p * yaws + j] > quality[best]:  # strictly: ties keep the first, as np.argmax
            best = p * yaws + j
    out_angle[p] = best - p * yaws
    out_quality[p] = quality[best]
    out.target[p] = grasps.target[best]
    out.failure[p] = grasps.failure[best]
    out.width[p] = grasps.width[best]
    out.depth[p] = grasps.depth[best]
    out.centre[p] = grasps.centre[best]
    out.antipodal[p] = grasps.antipodal[best]
    out.offset[p] = grasps.offset[best]


def best_jaw_yaws(heightfield: HeightField, points: np.ndarray, frames: np.ndarray, yaw_rad: np.ndarray, spec: JawSpec,
                  loads: ObjectLoads, device: str = "cpu", stages: StageTimes | None = None) -> tuple[JawGrasps, np.ndarray]:
    """Each point's best yaw by wrench resistance, picked on the device: (its (P,) grasps with their `quality`,
    (P,) int32 its index into `yaw_rad`). What `evaluate_jaw_yaws` finds, reduced to the yaw of highest quality
    of each point (the first of equal ones), and only those P grasps copied back (stage "best").
    """
    wp.init()
    poses = upload_yaw_poses(points, frames, yaw_rad, device)
    lap(stages, "poses in")
    return _launch(poses, heightfield, spec, device, stages, loads, best_of=len(yaw_rad))


def _launch(poses: DevicePoses, heightfield: HeightField, spec: JawSpec, device: str, stages: StageTimes | None,
            loads: ObjectLoads | None, best_of: int = 0) -> tuple[JawGrasps, np.ndarray | None]:
    """The grasp kernel on `poses` (then the quality kernel given `loads`, then with `best_of` K each point's
    best of its K yaws): (the grasps copied back, the best yaws' indices or None)."""
    n = poses.count
    out = _jaw_out(n, device)
    lap(stages, "outputs")
    if n:
        tables = [wp.array(t, dtype=float, device=device) for t in sample_tables(spec)]
        yawed = isinstance(poses.arrays, YawPoseArrays.instance_type)
        given, each_yaw = (no_poses(device), poses.arrays) if yawed else (poses.arrays, no_yaw_poses(device))
        inputs = [heightfield.kernel_arrays(device), jaw_struct(spec), given, each_yaw, int(yawed), *tables]
        lap(stages, "field in")
        wp.launch(_jaw_kernel, dim=n, inputs=inputs, outputs=[out], device=device)
        lap(stages, "kernel")
    quality = None
    if loads is not None:
        quality = launch_jaw_quality(poses.arrays, out.target, out.failure, out.width, out.offset, out.centre, spec, loads, device)
        lap(stages, "quality")
    angle = None
    if best_of:
        if quality is None or n % best_of:
            raise ValueError(f"the best of {best_of} yaws needs object loads and a multiple of {best_of} poses, got {n}")
        points = n // best_of
        angle = wp.empty(points, dtype=wp.int32, device=device)
        best_quality = wp.empty(points, dtype=float, device=device)
        best = _jaw_out(points, device)
        if points:
            wp.launch(_best_yaw_kernel, dim=points, inputs=[best_of, quality, out], outputs=[angle, best_quality, best], device=device)
        out, quality = best, best_quality
        lap(stages, "best")
    poses.check()
    grasps = JawGrasps(target=out.target.numpy(), failure=out.failure.numpy(), width_m=out.width.numpy(), depth_m=out.depth.numpy(),
                       centre=out.centre.numpy(), antipodal=out.antipodal.numpy(), offset_m=out.offset.numpy(),
                       quality=None if quality is None else quality.numpy())
    angle_out = None if angle is None else angle.numpy()
    lap(stages, "results out")
    return grasps, angle_out
