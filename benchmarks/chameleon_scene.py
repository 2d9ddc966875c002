"""The inputs the chameleon kernel benchmarks label (run from this folder's scripts): one s1 scene's height
field with its walls, its foreground points and their smoothed normals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ChameleonScene:
    """One rendered s1 scene as the chameleon's labels see it.

    Attributes
    ----------
    scene, view : the scene and its rendered view.
    field : the scene's `HeightField` for the chameleon spec.
    points : (G, 3) float world points of the view's foreground pixels, image order.
    normal : (G, 3) float32 approach axes along the smoothed surface normal (`ChameleonContactModel.approach`).
    """

    scene: object
    view: object
    field: object
    points: np.ndarray
    normal: np.ndarray

    @property
    def vertical(self) -> np.ndarray:
        """(G, 3) float32 straight-down approaches (the paper's evaluation)."""
        return np.tile(np.float32([0.0, 0.0, 1.0]), (len(self.points), 1))


def s1_pipeline(settle: str = "none"):
    """The s1 scenario's `ScenePipeline` with the installed plugins, settled by `settle` ("physx" or "none")."""
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry

    return ScenePipeline(PipelineConfig.for_scenario("s1", settle={"engine": settle}), load_registry())


def chameleon_scene(pipeline, seed: int, spec) -> ChameleonScene:
    """Scene `seed` of `pipeline`, rendered, with the height field, points and normals for `spec` (`ChameleonSpec`)."""
    from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel, scene_heightfield

    scene = pipeline.scene(seed)
    view = pipeline.render(scene)
    field = scene_heightfield(scene.geometry(pipeline.bank), scene.table_size_m, spec)
    points = view.points_world()[view.mask]
    normal = ChameleonContactModel(spec).approach(view, points, view.object_ids[view.mask])
    return ChameleonScene(scene=scene, view=view, field=field, points=points, normal=normal)
