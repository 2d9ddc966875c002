"""The suction cup as biggrasp sees it: labels of a view, or any grasp poses, with their wrench limits."""

from __future__ import annotations

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults, WrenchLimits
from biggrasp.labelling import label_image
from biggrasp.plugins.suction.kernel import CupSeals, evaluate_cups
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.quality import QualityContext, grasp_holds, wrench_resistance
from biggrasp.render.heightfield import HeightField, render_heightfield, surface_above
from biggrasp.render.raycast import MeshBank
from biggrasp.render.smoothing import approach_rule, chosen_axis
from biggrasp.render.view import RenderedView
from biggrasp.wrench import friction_polygon

EXTRA_UNITS = {"sealed": "1", "strain": "1", "failure": "1", "centre_m": "m", "vacuum_force_n": "N"}


def cup_wrench_rows(spec: SuctionSpec) -> tuple[np.ndarray, np.ndarray]:
    """The linear constraints (A (19, 6), limit (19,)) on the wrench u = (f, τ / r) a sealed cup applies to the
    object, in its frame (z = approach) about the lip's centre.

    With N = V - f_z the lip's normal load (the vacuum presses it on with V, pulling the object takes some):
    friction |f_t| <= μ N, bending |τ_t| <= (r / 2) N (the lip stays pressed all round: a linear pressure
    over a ring of radius r carries at most N r / 2), torsion |τ_z| <= μ r N, and f_z <= V. Each disc is the
    octagon inscribed in it (exact along the frame's axes and diagonals).
    """
    mu, v = spec.friction, spec.vacuum_force_n
    normals, c8 = friction_polygon(8)
    rows, limits = [], []
    for nx, ny in normals:  # friction
        rows.append([nx, ny, c8 * mu, 0.0, 0.0, 0.0])
        limits.append(c8 * mu * v)
    for nx, ny in normals:  # bending, torques scaled by 1 / r
        rows.append([0.0, 0.0, 0.5 * c8, nx, ny, 0.0])
        limits.append(0.5 * c8 * v)
    for sign in (1.0, -1.0):  # torsion
        rows.append([0.0, 0.0, mu, 0.0, 0.0, sign])
        limits.append(mu * v)
    rows.append([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # the vacuum's pull
    limits.append(v)
    return np.asarray(rows), np.asarray(limits)


def cup_results(seals: CupSeals, poses: GraspPoses, spec: SuctionSpec) -> GraspResults:
    """The kernel's seals as `GraspResults`: V along the approach where the lip seals, the cup's wrench
    polytope about the lip's centre."""
    A, limit = cup_wrench_rows(spec)
    r = spec.cup_radius_m
    scale = np.array([1.0, 1.0, 1.0, 1.0 / r, 1.0 / r, 1.0 / r])
    force = np.where(seals.sealed, np.float32(spec.vacuum_force_n), np.float32(0.0)).astype(np.float32)
    return GraspResults(
        poses=poses,
        target=seals.target,
        contact=seals.sealed & (seals.target >= 1),
        force_n=force,
        max_force_n=spec.vacuum_force_n,
        safety=spec.safety,
        wrench=WrenchLimits(A=A, limit=limit, scale=np.broadcast_to(scale, (len(poses), 6)), origin=seals.centre.astype(np.float64),
                            frame=poses.rotation),
        extras={"sealed": seals.sealed, "strain": seals.strain, "failure": seals.failure, "centre_m": seals.centre, "vacuum_force_n": force},
        extra_units=EXTRA_UNITS,
    )


def scene_heightfield(scene, spec: SuctionSpec, bank: MeshBank) -> HeightField:
    """The height field over the table plus the search margin, at the spec's cell size, walls located."""
    half = scene.table_size_m / 2.0 + spec.field_margin_m
    return render_heightfield(scene.geometry(bank), (-half, -half), (half, half), spec.heightfield_cell_m)


def lip_frames(poses: GraspPoses) -> GraspPoses:
    """`poses` with each frame's x axis the one `GraspPoses.from_approach` gives its approach (no yaw).

    A cup is axisymmetric, but its model's lip is a ring of n vertices at angles θ_i from the frame's x axis,
    so turning the frame about the approach moves where the ring samples the surface, and on a lip near an
    edge or at the strain limit that decides the seal. Labels pose their cups with `from_approach`; the arm
    reaches a grasp with its tool turned however the IK left it (the rotation about the axis is free), and
    the executor evaluates that pose. With the frame set by the axis alone, a label and the executor's
    evaluation at the same position and axis are the same cup."""
    return GraspPoses.from_approach(poses.position, poses.approach)


class SuctionContactModel:
    """Labels every foreground pixel of a view with the cup's approach axis, seal and wrench resistance.

    Parameters
    ----------
    spec : cup and model parameters.
    device : Warp device for the height field, the approach axes and the seal kernel.
    """

    def __init__(self, spec: SuctionSpec, device: str = "cpu") -> None:
        self.spec = spec
        self.device = device
        self.bank = MeshBank(device)

    def approach(self, view: RenderedView, points: np.ndarray, objects: np.ndarray) -> np.ndarray:
        """(G, 3) approach axes: the seen surface normal smoothed over the cup's radius (or vertical)."""
        return approach_rule(view, points, objects, self.spec.approach, self.spec.approach_radius_m, self.spec.max_tilt_rad, self.device)

    def evaluate(self, scene, poses: GraspPoses, field: HeightField | None = None) -> GraspResults:
        """Cups at world poses on `scene`, each set by its position and approach alone (`lip_frames`): the
        results' poses are those frames."""
        if field is None:
            field = scene_heightfield(scene, self.spec, self.bank)
        poses = lip_frames(poses)
        return cup_results(evaluate_cups(field, poses.position, poses.rotation, self.spec, self.device), poses, self.spec)

    def label(self, view: RenderedView, scene) -> LabelMaps:
        mask = view.mask
        points = view.points_world()[mask]
        poses = GraspPoses.from_approach(points, self.approach(view, points, view.object_ids[mask]))
        results = self.evaluate(scene, poses)
        context = QualityContext.for_labels(view, scene, mask)
        quality = wrench_resistance(results, context)
        held = grasp_holds(results, context)
        maps = {
            "approach": label_image(poses.approach.astype(np.float32), mask),
            "quality": label_image(quality, mask),
            "sealed": label_image(results.contact.astype(np.float32), mask),
            "holds": label_image(held.astype(np.float32), mask),
            "strain": label_image(results.extras["strain"], mask),
            "seal_failure": label_image(results.extras["failure"], mask, np.int32),
            "target": label_image(results.target, mask, np.int32),
        }
        return LabelMaps(mask=mask, maps=maps, results=results, metric="wrench_resistance")

    def grasp_at(self, view: RenderedView, scene, xy: np.ndarray, approach: np.ndarray | None = None) -> GraspResults:
        """One cup at the surface point above world (x, y), on a height field local to the cup."""
        field, point, owner = surface_above(scene.geometry(self.bank), xy, self.spec.field_margin_m, self.spec.heightfield_cell_m)
        axis = chosen_axis(approach, owner, lambda: self.approach(view, point, np.array([owner])))
        return self.evaluate(scene, GraspPoses.from_approach(point, axis), field)
