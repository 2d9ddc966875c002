"""A rigid point probe pushed along the surface normal.

Its holding force is the upward component of the surface normal at the point, in newtons (1 N on a level
top face, 0 on a wall), which is what a small rigid suction point would care about first; its quality is
BIG-Net's eq. (17) of that force. It exists to exercise the gripper contract from outside the biggrasp
repository: a spec, map declarations and a contact model with label, evaluate and grasp_at, in NumPy only.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.labelling import label_image
from biggrasp.maps import MapSpec
from biggrasp.quality import force_ratio
from biggrasp.registry import GripperDefinition
from biggrasp.render.heightfield import render_heightfield
from biggrasp.render.raycast import MeshBank


class ProbeSpec(Config):
    min_normal_z: float = Field(0.2, ge=0.0, le=1.0, description="normals flatter than this give no force")
    cell_m: float = Field(0.001, gt=0.0, le=0.01, description="height field grid of evaluate(), metres")


def probe_maps(spec: ProbeSpec) -> list[MapSpec]:
    return [
        MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3),
        MapSpec(name="direction", channels=3, unit="1", bounds=(-1.0, 1.0), precision=1e-3, draw="rgb", channel_names=("x", "y", "z")),
    ]


class ProbeContactModel:
    def __init__(self, spec: ProbeSpec, device: str = "cpu") -> None:
        self.spec = spec
        self.device = device
        self.bank = MeshBank(device)

    def _results(self, poses: GraspPoses, normals: np.ndarray, owners: np.ndarray) -> GraspResults:
        nz = normals[:, 2]
        force = np.where((nz >= self.spec.min_normal_z) & (owners >= 1), nz, 0.0).astype(np.float32)
        return GraspResults(poses=poses, target=owners, contact=force > 0, force_n=force, max_force_n=1.0, safety=1.0,
                            extras={"normal": normals.astype(np.float32)})

    def evaluate(self, scene, poses: GraspPoses) -> GraspResults:
        """The normal of the scene's height field under each pose."""
        half = scene.table_size_m / 2.0 + 0.01
        field = render_heightfield(scene.geometry(self.bank), (-half, -half), (half, half), self.spec.cell_m)
        _, owner, gx, gy = field.sample_slope(poses.position[:, :2])
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1).astype(np.float64)
        return self._results(poses, n / np.linalg.norm(n, axis=1)[:, None], owner)

    def label(self, view, scene) -> LabelMaps:
        mask = view.mask
        normals = view.normals[mask].astype(np.float64)
        poses = GraspPoses.from_approach(view.points_world()[mask], np.tile([0.0, 0.0, 1.0], (int(mask.sum()), 1)))
        results = self._results(poses, normals, view.object_ids[mask])
        maps = {"quality": label_image(force_ratio(results) * (results.force_n > 0), mask),
                "direction": label_image(normals.astype(np.float32), mask)}
        return LabelMaps(mask=mask, maps=maps, results=results, metric="force_ratio")

    def grasp_at(self, view, scene, xy, approach=None) -> GraspResults:
        z = float(view.points_world()[view.mask][:, 2].max()) if view.mask.any() else 0.0
        poses = GraspPoses.from_approach(np.array([[xy[0], xy[1], z]]), np.array([[0.0, 0.0, 1.0]]) if approach is None else np.asarray(approach)[None])
        return self.evaluate(scene, poses)


def biggrasp_grippers() -> list[GripperDefinition]:
    return [GripperDefinition(name="probe", spec_model=ProbeSpec, contact_model=ProbeContactModel, map_specs=probe_maps,
                              default_metric="force_ratio", description="rigid point probe (test plugin)")]
