"""The pad as biggrasp sees it: labels of a view, or any grasp poses with the wrenches the adhesion holds."""

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults, WrenchLimits
from biggrasp.labelling import label_image
from biggrasp.quality import QualityContext, grasp_holds, wrench_resistance
from biggrasp.render.heightfield import render_heightfield
from biggrasp.render.raycast import MeshBank
from biggrasp.render.smoothing import approach_axes, smoothed_normals
from biggrasp.wrench import friction_polygon

from biggrasp_gecko_pad.kernel import evaluate_pads


def pad_wrench_rows(spec):
    """u = (f, τ / a) in the pad's frame about its centre, with P = σ_n a² φ and S = σ_s a² φ for a contact share φ:
    pulling and peeling share the adhesive's stress, f_z + 6 |τ_t| / a <= P; shear |f_t| <= S; torsion |τ_z| <= S a / 3.
    The rows hold for φ = 1; `pad_results` scales the limits by φ."""
    normals, c8 = friction_polygon(8)
    pull, shear = spec.max_pull_n, spec.shear_stress_pa * spec.area_m2
    rows = [[0.0, 0.0, c8, 6.0 * nx, 6.0 * ny, 0.0] for nx, ny in normals]
    limits = [c8 * pull] * 8
    rows += [[nx, ny, 0.0, 0.0, 0.0, 0.0] for nx, ny in normals]
    limits += [c8 * shear] * 8
    rows += [[0.0, 0.0, 0.0, 0.0, 0.0, 3.0], [0.0, 0.0, 0.0, 0.0, 0.0, -3.0]]
    limits += [shear, shear]
    return np.asarray(rows), np.asarray(limits)


def pad_results(contacts, poses, spec) -> GraspResults:
    A, limit = pad_wrench_rows(spec)
    share = contacts.fraction.astype(np.float64)
    scale = np.tile([1.0, 1.0, 1.0, 1.0 / spec.side_m, 1.0 / spec.side_m, 1.0 / spec.side_m], (len(poses), 1))
    origin = poses.position + contacts.rest_m[:, None].astype(np.float64) * poses.approach
    return GraspResults(
        poses=poses, target=contacts.target, contact=(contacts.fraction > 0) & (contacts.target >= 1),
        force_n=(spec.max_pull_n * contacts.fraction).astype(np.float32), max_force_n=spec.max_pull_n, safety=spec.safety,
        wrench=WrenchLimits(A=A, limit=share[:, None] * limit[None, :], scale=scale, origin=origin, frame=poses.rotation),
        extras={"contact": contacts.fraction, "rest_m": contacts.rest_m}, extra_units={"contact": "1", "rest_m": "m"},
    )


class GeckoPadModel:
    def __init__(self, spec, device="cpu"):
        self.spec = spec
        self.device = device
        self.bank = MeshBank(device)

    def field(self, scene, centre=(0.0, 0.0), half=None):
        half = half if half is not None else scene.table_size_m / 2.0 + self.spec.side_m + self.spec.line_steps * self.spec.line_step_m
        lo, hi = np.asarray(centre) - half, np.asarray(centre) + half
        return render_heightfield(scene.geometry(self.bank), lo, hi, self.spec.heightfield_cell_m)

    def evaluate(self, scene, poses: GraspPoses, field=None) -> GraspResults:
        field = field if field is not None else self.field(scene)
        return pad_results(evaluate_pads(field, poses.position, poses.rotation, self.spec, self.device), poses, self.spec)

    def approach(self, view, points, objects):
        sums = smoothed_normals(view, points, objects, self.spec.approach_radius_m, self.device)
        return approach_axes(sums, self.spec.max_tilt_rad)

    def label(self, view, scene) -> LabelMaps:
        mask = view.mask
        points = view.points_world()[mask]
        poses = GraspPoses.from_approach(points, self.approach(view, points, view.object_ids[mask]))
        results = self.evaluate(scene, poses)
        context = QualityContext.for_labels(view, scene, mask)
        maps = {
            "quality": label_image(wrench_resistance(results, context), mask),
            "contact": label_image(results.extras["contact"], mask),
            "approach": label_image(poses.approach.astype(np.float32), mask),
            "holds": label_image(grasp_holds(results, context).astype(np.float32), mask),
        }
        return LabelMaps(mask=mask, maps=maps, results=results, metric="wrench_resistance")

    def grasp_at(self, view, scene, xy, approach=None) -> GraspResults:
        field = self.field(scene, xy, self.spec.side_m + self.spec.line_steps * self.spec.line_step_m)
        z, owner = field.sample(np.asarray(xy, dtype=np.float64)[None])
        point = np.array([[xy[0], xy[1], float(z[0])]])
        if approach is not None:
            axis = np.asarray(approach, dtype=np.float64)[None] / np.linalg.norm(approach)
        else:
            axis = self.approach(view, point, owner[:1]) if owner[0] >= 1 else np.array([[0.0, 0.0, 1.0]])
        return self.evaluate(scene, GraspPoses.from_approach(point, axis), field)
