"""Grippers that satisfy the contract's types but whose labels go wrong at run time, one way each:
``faulty_raises`` raises, ``faulty_shape`` returns a quality map of the wrong shape, ``faulty_nan`` NaN,
``faulty_bounds`` a quality above its declared bound of 1."""

from __future__ import annotations

import numpy as np

from biggrasp.config import Config
from biggrasp.contact import LabelMaps
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.maps import MapSpec
from biggrasp.registry import GripperDefinition

FAULTS = ("raises", "shape", "nan", "bounds")


class FaultySpec(Config):
    pass


def faulty_maps(spec):
    return [MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3)]


def model_for(fault: str):
    class FaultyModel:
        def __init__(self, spec, device="cpu"):
            self.spec = spec
            self.device = device

        def evaluate(self, scene, poses):
            g = len(poses)
            return GraspResults(poses=poses, target=np.ones(g, np.int32), contact=np.ones(g, bool), force_n=np.ones(g, np.float32), max_force_n=1.0, safety=1.0)

        def label(self, view, scene):
            if fault == "raises":
                raise RuntimeError("the pad model diverged")
            mask = view.mask
            quality = np.where(mask, np.float32(0.5), np.float32(0.0))
            if fault == "shape":
                quality = quality[:-1]
            elif fault == "nan":
                quality = np.where(mask, np.float32(np.nan), np.float32(0.0))
            elif fault == "bounds":
                quality = np.where(mask, np.float32(1.5), np.float32(0.0))
            poses = GraspPoses.from_approach(view.points_world()[mask], np.tile([0.0, 0.0, 1.0], (int(mask.sum()), 1)))
            return LabelMaps(mask=mask, maps={"quality": quality}, results=self.evaluate(scene, poses))

        def grasp_at(self, view, scene, xy, approach=None):
            return self.evaluate(scene, GraspPoses.from_approach(np.array([[xy[0], xy[1], 0.0]]), np.array([[0.0, 0.0, 1.0]])))

    return FaultyModel


def biggrasp_grippers() -> list[GripperDefinition]:
    return [GripperDefinition(name=f"faulty_{fault}", spec_model=FaultySpec, contact_model=model_for(fault), map_specs=faulty_maps,
                              default_metric="force_ratio", description=f"test gripper that fails: {fault}") for fault in FAULTS]
