"""The parallel jaw as biggrasp sees it: per pixel the best of its yaw angles, or any grasp poses."""

from __future__ import annotations

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults, WrenchLimits, approach_frames, turned_frames
from biggrasp.labelling import label_image
from biggrasp.plugins.jaw.kernel import JawGrasps, best_jaw_yaws, evaluate_jaws
from biggrasp.plugins.jaw.quality import ObjectLoads
from biggrasp.plugins.jaw.rules import yaw_angles
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.quality import QualityContext, grasp_holds
from biggrasp.render.heightfield import HeightField, render_heightfield, surface_above
from biggrasp.render.raycast import MeshBank
from biggrasp.render.smoothing import approach_rule, chosen_axis
from biggrasp.render.view import RenderedView
from biggrasp.wrench import friction_polygon

EXTRA_UNITS = {"graspable": "1", "failure": "1", "width_m": "m", "depth_m": "m", "centre_m": "m", "antipodal": "1", "offset_m": "m", "yaw_rad": "rad"}


def jaw_wrench_rows(spec: JawSpec) -> tuple[np.ndarray, np.ndarray]:
    """The linear constraints (A (20, 6), limit (20,)) on the wrench u = (f, τ_x / r_t, 2 τ_y / w, 2 τ_z / w) the
    fingers apply to the object, in the grasp frame (x the closing axis) about the contacts' midpoint.

    Each finger presses with N_1 = F - f_x / 2 (the +x finger) and N_2 = F + f_x / 2, both >= 0, and holds a
    friction force t_i in its contact plane with |t_i| <= μ N_i; with f_t = t_1 + t_2 and the couple
    d = t_1 - t_2 = (2 τ_z / w, -2 τ_y / w) that gives |f_t + d| + μ f_x <= 2 μ F and |f_t - d| - μ f_x <= 2 μ F,
    each disc the octagon inscribed in it; torsion about the closing axis |τ_x| <= 2 μ r_t F (soft pads).
    Rows 0-7 hold the +x finger's friction (facet k's y component c_k), rows 8-15 the -x finger's (`squeeze_offsets`
    shifts their limits for contacts that do not face each other).
    """
    mu, force = spec.friction, spec.grip_force_n
    normals, c8 = friction_polygon(8)
    rows, limits = [], []
    for c, s in normals:  # the +x finger's friction
        rows.append([c8 * mu, c, s, 0.0, -s, c])
        limits.append(2.0 * c8 * mu * force)
    for c, s in normals:  # the -x finger's friction
        rows.append([-c8 * mu, c, s, 0.0, s, -c])
        limits.append(2.0 * c8 * mu * force)
    rows += [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]  # both fingers keep pressing
    limits += [2.0 * force, 2.0 * force]
    rows += [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, -1.0, 0.0, 0.0]]  # torsion, scaled by 1 / r_t
    limits += [2.0 * mu * force, 2.0 * mu * force]
    return np.asarray(rows), np.asarray(limits)


def squeeze_offsets(spec: JawSpec, width_m: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """Per-grasp limits (G, 20) for contacts `offset_m` apart across the fingers: the squeeze then turns the
    object about the approach axis with F · offset, which the fingers' friction must cancel: d_y = 2 τ_z / w -
    2 F offset / w, so row k of the +x finger gains c_k · 2 F offset / w and the -x finger's row k loses it."""
    A, limit = jaw_wrench_rows(spec)
    shift = 2.0 * spec.grip_force_n * np.asarray(offset_m, dtype=np.float64) / np.maximum(np.asarray(width_m, dtype=np.float64), 1e-4)
    out = np.multiply.outer(shift, squeeze_rows(A, limit))  # two passes over the (G, 20) limits, not four
    out += limit
    return out


def squeeze_rows(A: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """(20,) float64: how much of 2 F offset / w each row's limit gains (`squeeze_offsets`): the facet's y
    component c_k for the +x finger's rows, -c_k for the -x finger's, 0 for the rest."""
    c = A[:8, 1]  # the facets' y components
    per_row = np.zeros(len(limit))
    per_row[:8], per_row[8:16] = c, -c
    return per_row


def jaw_results(grasps: JawGrasps, poses: GraspPoses, spec: JawSpec) -> GraspResults:
    """The kernel's grasps as `GraspResults`: 2 μ F along the approach where the grasp is antipodal, the
    fingers' wrench polytope about the contacts' midpoint."""
    A, limit = jaw_wrench_rows(spec)
    graspable = grasps.graspable
    half_width = np.maximum(grasps.width_m.astype(np.float64), 1e-4) / 2.0  # torque lever of the contacts; floored for no contact
    scale = np.ones((len(poses), 6))
    scale[:, 3] = 1.0 / max(spec.torsion_radius_m, 1e-6)
    scale[:, 4] = 1.0 / half_width
    scale[:, 5] = 1.0 / half_width
    force = np.where(graspable, np.float32(spec.pull_force_n), np.float32(0.0)).astype(np.float32)
    x = poses.closing_axis
    yaw = np.arctan2(x[:, 1], x[:, 0])
    return GraspResults(
        poses=poses,
        target=grasps.target,
        contact=graspable & (grasps.target >= 1),
        force_n=force,
        max_force_n=spec.pull_force_n,
        safety=spec.safety,
        wrench=WrenchLimits(A=A, limit=squeeze_offsets(spec, grasps.width_m, grasps.offset_m), scale=scale,
                            origin=grasps.centre.astype(np.float64), frame=poses.rotation),
        extras={"graspable": graspable, "failure": grasps.failure, "width_m": grasps.width_m, "depth_m": grasps.depth_m,
                "centre_m": grasps.centre, "antipodal": grasps.antipodal, "offset_m": grasps.offset_m, "yaw_rad": yaw},
        extra_units=EXTRA_UNITS,
    )


def scene_heightfield(scene, spec: JawSpec, bank: MeshBank) -> HeightField:
    half = scene.table_size_m / 2.0 + spec.field_margin_m
    return render_heightfield(scene.geometry(bank), (-half, -half), (half, half), spec.heightfield_cell_m)


def best_angles(quality: np.ndarray, angles: int) -> np.ndarray:
    """(P,) index of each pixel's best yaw from qualities (P * angles,) in pixel-major order (ties: the first)."""
    return np.argmax(quality.reshape(-1, angles), axis=1)


def jaw_label_maps(mask: np.ndarray, results: GraspResults, quality: np.ndarray, context: QualityContext) -> LabelMaps:
    """The label maps of the best grasps `results` of the pixels of `mask` (``np.nonzero`` order) and their
    `quality` (P,) float32."""
    held = grasp_holds(results, context)
    phi = results.extras["yaw_rad"]
    width = np.where(results.extras["graspable"], results.extras["width_m"], np.float32(0.0)).astype(np.float32)
    maps = {
        "quality": label_image(quality, mask),
        "cos2phi": label_image(np.cos(2.0 * phi).astype(np.float32), mask),
        "sin2phi": label_image(np.sin(2.0 * phi).astype(np.float32), mask),
        "width": label_image(width, mask),
        "graspable": label_image(results.contact.astype(np.float32), mask),
        "holds": label_image(held.astype(np.float32), mask),
        "grasp_failure": label_image(results.extras["failure"], mask, np.int32),
        "target": label_image(results.target, mask, np.int32),
    }
    return LabelMaps(mask=mask, maps=maps, results=results, metric="wrench_resistance")


class JawContactModel:
    """Labels every foreground pixel with the jaw's best grasp over its yaw angles: Q, cos 2φ, sin 2φ, width.

    Parameters
    ----------
    spec : gripper and model parameters.
    device : Warp device for the height field and the grasp kernel.
    """

    def __init__(self, spec: JawSpec, device: str = "cpu") -> None:
        self.spec = spec
        self.device = device
        self.bank = MeshBank(device)

    def approach(self, view: RenderedView, points: np.ndarray, objects: np.ndarray) -> np.ndarray:
        return approach_rule(view, points, objects, self.spec.approach, self.spec.approach_radius_m, self.spec.max_tilt_rad, self.device)

    def poses(self, points: np.ndarray, axes: np.ndarray) -> GraspPoses:
        """Every yaw of every point: (P * angles) poses, pixel-major."""
        k = self.spec.angles
        return GraspPoses.from_approach_yaws(points, axes, yaw_angles(k))

    def evaluate(self, scene, poses: GraspPoses, field: HeightField | None = None) -> GraspResults:
        """Jaw grasps at world poses on `scene`; each pose's frame x axis is its closing axis."""
        if field is None:
            field = scene_heightfield(scene, self.spec, self.bank)
        return jaw_results(evaluate_jaws(field, poses.position, poses.rotation, self.spec, self.device), poses, self.spec)

    def _best(self, scene, points: np.ndarray, axes: np.ndarray, context: QualityContext, field=None):
        """Each point's best yaw by the default metric (its loads from `context`): (its results, its quality). The kernel's threads make
        every yaw's frame from the point's yaw-0 frame, score it on the kernel's device (`quality.launch_jaw_quality`,
        what `wrench_resistance` finds on its results) and keep each point's best yaw there (`kernel.best_jaw_yaws`);
        only those become `GraspPoses` and `GraspResults`, the poses `poses` gives them."""
        if field is None:
            field = scene_heightfield(scene, self.spec, self.bank)
        k = self.spec.angles
        frames, yaw = approach_frames(axes), yaw_angles(k)
        best, angle = best_jaw_yaws(field, points, frames, yaw, self.spec, ObjectLoads.of(context.masses_kg, context.centres_m), self.device)
        poses = GraspPoses(np.asarray(points, dtype=np.float64).reshape(-1, 3), turned_frames(frames, np.cos(yaw)[angle], np.sin(yaw)[angle]))
        return jaw_results(best, poses, self.spec), best.quality

    def label(self, view: RenderedView, scene) -> LabelMaps:
        mask = view.mask
        points = view.points_world()[mask]
        axes = self.approach(view, points, view.object_ids[mask])
        context = QualityContext.for_labels(view, scene, mask)
        results, quality = self._best(scene, points, axes, context)
        return jaw_label_maps(mask, results, quality, context)

    def grasp_at(self, view: RenderedView, scene, xy: np.ndarray, approach: np.ndarray | None = None) -> GraspResults:
        """The best yaw at the surface point above world (x, y), on a height field local to the gripper."""
        field, point, owner = surface_above(scene.geometry(self.bank), xy, self.spec.field_margin_m, self.spec.heightfield_cell_m)
        axis = chosen_axis(approach, owner, lambda: self.approach(view, point, np.array([owner])))
        results, _ = self._best(scene, point, axis, QualityContext.of(view, scene, view.camera.project(point)), field)
        return results
