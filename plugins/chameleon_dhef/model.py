"""The chameleon contact model as biggrasp sees it: a rendered view in, per-pixel labels out; or any poses."""

from __future__ import annotations

import math

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.labelling import label_image
from biggrasp.plugins.chameleon_dhef.kernel import evaluate_grasps
from biggrasp.plugins.chameleon_dhef.result import GraspForces
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.quality import QualityContext, grasp_holds, mass_centre_weight_at, target_weights_n
from biggrasp.render.heightfield import HeightField, render_heightfield, surface_above
from biggrasp.render.raycast import MeshBank, SceneGeometry
from biggrasp.render.smoothing import approach_rule, chosen_axis
from biggrasp.render.view import RenderedView

LABEL_UNITS = {
    "direction": "1",
    "quality": "1",
    "quality_basic": "1",
    "quality_lift": "1",
    "step": "m",
    "force_z": "N",
    "force_vac": "N",
    "force_wrap": "N",
    "force_infl": "N",
    "sealed": "1",
    "holds": "1",
    "weight": "N",
    "target": "1",
    "reached": "1",
    "grasp_point": "m",
    "approach": "1",
}

# GraspResults.extras: the kernel's outputs per grasp, and their units.
EXTRA_UNITS = {
    "force_vac_n": "N",
    "force_wrap_n": "N",
    "force_infl_n": "N",
    "force_z_n": "N",
    "quality": "1",
    "direction": "1",
    "step_m": "m",
    "sealed": "1",
    "contact_area_m2": "m2",
    "grasp_point_m": "m",
    "reached": "1",
    "lift_m": "m",
}



def field_margin_m(spec: ChameleonSpec) -> float:
    """How far past the grasp points the height field must reach: the rim plus the horizontal travel of an
    approach line tilted `max_tilt_rad` over the pad's height, plus two cells."""
    return spec.bottom_radius_m + (spec.pad_height_m + spec.bottom_radius_m) * math.tan(spec.max_tilt_rad) + 2.0 * spec.heightfield_cell_m


def scene_heightfield(geometry: SceneGeometry, table_size_m: float, spec: ChameleonSpec) -> HeightField:
    """The height field over the table plus a pad radius of margin, at the spec's cell size, walls located."""
    half = table_size_m / 2.0 + spec.bottom_radius_m + 2.0 * spec.heightfield_cell_m
    return render_heightfield(geometry, (-half, -half), (half, half), spec.heightfield_cell_m)


def grasp_results(forces: GraspForces, poses: GraspPoses, spec: ChameleonSpec) -> GraspResults:
    """The kernel's forces as the contract's `GraspResults`: F_z is the holding force (no wrench limits);
    the mechanism engages where the pad touches an object."""
    return GraspResults(
        poses=poses,
        target=forces.target,
        contact=(forces.target >= 1) & (forces.contact_area_m2 > 0),
        force_n=forces.force_z_n,
        max_force_n=spec.max_force_n,
        safety=spec.safety,
        extras={
            "force_vac_n": forces.force_vac_n,
            "force_wrap_n": forces.force_wrap_n,
            "force_infl_n": forces.force_infl_n,
            "force_z_n": forces.force_z_n,
            "quality": forces.quality,
            "direction": forces.direction,
            "step_m": forces.step_m,
            "sealed": forces.sealed,
            "contact_area_m2": forces.contact_area_m2,
            "grasp_point_m": forces.grasp_point,
            "reached": forces.reached,
            "lift_m": forces.lift_m,
        },
        extra_units=EXTRA_UNITS,
    )


class ChameleonContactModel:
    """Labels every foreground pixel of a view with the chameleon pad's D, Q, S, forces, seal and lift.

    Parameters
    ----------
    spec : gripper and model parameters.
    device : Warp device for the height field, the approach axes and the grasp kernel.
    """

    def __init__(self, spec: ChameleonSpec, device: str = "cpu") -> None:
        self.spec = spec
        self.device = device
        self.bank = MeshBank(device)

    def approach(self, view: RenderedView, points: np.ndarray, objects: np.ndarray) -> np.ndarray:
        """(G, 3) approach axes at world points of the given objects: the spec's rule (normal or vertical)."""
        return approach_rule(view, points, objects, self.spec.approach, self.spec.approach_radius_m, self.spec.max_tilt_rad, self.device)

    def forces(self, scene, points: np.ndarray, approach: np.ndarray, field: HeightField | None = None) -> GraspForces:
        """The kernel's forces of grasps at world points (G, 3) metres along unit approach axes (G, 3), a_z > 0,
        on the scene's height field (built when not given)."""
        if field is None:
            field = scene_heightfield(scene.geometry(self.bank), scene.table_size_m, self.spec)
        return evaluate_grasps(field, points, approach, self.spec, self.device)

    def evaluate(self, scene, poses: GraspPoses) -> GraspResults:
        """Grasps at world poses on `scene`: the pad at each position along each approach axis (the pad is
        axisymmetric, so the frame's x axis plays no part)."""
        return grasp_results(self.forces(scene, poses.position, poses.approach), poses, self.spec)

    def label(self, view: RenderedView, scene) -> LabelMaps:
        mask = view.mask
        points = view.points_world()[mask]
        axes = self.approach(view, points, view.object_ids[mask])
        poses = GraspPoses.from_approach(points, axes)
        forces = self.forces(scene, poses.position, poses.approach)
        results = grasp_results(forces, poses, self.spec)
        context = QualityContext.for_labels(view, scene, mask)
        # eq. (20), the default metric ("mass_centre"): eq. (17) from the kernel times the mass-centre factor
        quality = (forces.quality * mass_centre_weight_at(context.uv, forces.target, context.object_ids, context.centres_px)).astype(np.float32)
        lifts = grasp_holds(results, context)
        weight = target_weights_n(forces.target, context.masses_kg)
        maps = {
            "direction": label_image(forces.direction, mask),
            "quality": label_image(quality, mask),
            "quality_basic": label_image(forces.quality, mask),
            "quality_lift": label_image(np.where(lifts, quality, np.float32(0)), mask),
            "step": label_image(forces.step_m, mask),
            "force_z": label_image(forces.force_z_n, mask),
            "force_vac": label_image(forces.force_vac_n, mask),
            "force_wrap": label_image(forces.force_wrap_n, mask),
            "force_infl": label_image(forces.force_infl_n, mask),
            "sealed": label_image(forces.sealed.astype(np.float32), mask),
            "holds": label_image(lifts.astype(np.float32), mask),
            "weight": label_image(weight, mask),
            "target": label_image(forces.target, mask, np.int32),
            "reached": label_image(forces.reached.astype(np.float32), mask),
            "grasp_point": label_image(forces.grasp_point, mask),
            "approach": label_image(forces.approach, mask),
        }
        return LabelMaps(mask=mask, maps=maps, units=LABEL_UNITS, results=results, metric="mass_centre")

    def grasp_at(self, view: RenderedView, scene, xy: np.ndarray, approach: np.ndarray | None = None) -> GraspResults:
        """One grasp at the surface point above world (x, y), on a height field local to the pad.

        The approach is `approach` (3,) if given, else the spec's rule at that point (vertical over the
        table or nothing).
        """
        field, point, owner = surface_above(scene.geometry(self.bank), xy, field_margin_m(self.spec), self.spec.heightfield_cell_m)
        axis = chosen_axis(approach, owner, lambda: self.approach(view, point, np.array([owner])))
        poses = GraspPoses.from_approach(point, axis)
        return grasp_results(evaluate_grasps(field, poses.position, poses.approach, self.spec, self.device), poses, self.spec)
