"""Small scenes for single picks: built-in objects standing on the table where you put them."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from biggrasp.objects.sets import BuiltinObjectSet, ObjectSetConfig
from biggrasp.scene.document import PlacedObject, SceneDocument
from biggrasp.scene.scene import Scene

GENERATOR_NAME = "placed-builtin"


def builtin_objects_scene(
    placements: Sequence[tuple[str, tuple[float, float]]],
    *,
    scale: float = 1.0,
    yaw_rad: float = 0.0,
    density_kg_m3: float = 500.0,
    table_size_m: float = 0.35,
    cache_dir: str | None = None,
    pose_index: int = 0,
) -> tuple[Scene, BuiltinObjectSet]:
    """Built-in objects, each (name, (x, y) metres) in a resting pose with its mass centre over (x, y), ids
    1.. in the given order. Nothing checks that they do not overlap. `pose_index` picks each object's
    resting pose by rank of probability (0: the most probable; an object with fewer poses takes its last).

    Returns the scene and the object set it was made from (for `objects.collision.collision_parts`);
    `cache_dir` is the set's cache of stable poses (default: biggrasp's cache folder).
    """
    settings = {"kind": "builtin", "scales": [scale], "density_kg_m3": density_kg_m3}
    if cache_dir is not None:
        settings["cache_dir"] = str(cache_dir)
    objects = BuiltinObjectSet(ObjectSetConfig.parse(settings))
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    yaw = np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    placed, models = [], []
    for k, (name, xy) in enumerate(placements, start=1):
        model = objects.model(name, scale)
        T = yaw @ model.stable_poses[min(pose_index, len(model.stable_poses) - 1)]
        com = T[:3, :3] @ model.centre_of_mass + T[:3, 3]
        T[0, 3] += xy[0] - com[0]
        T[1, 3] += xy[1] - com[1]
        placed.append(
            PlacedObject(
                id=k,
                name=model.name,
                source=model.source,
                scale=model.scale,
                pose=T.tolist(),
                mass_kg=model.mass_kg,
                centre_of_mass_m=(T[:3, :3] @ model.centre_of_mass + T[:3, 3]).tolist(),
                layer=1,
                supported_by=[0],
            )
        )
        models.append(model)
    document = SceneDocument(
        generator=GENERATOR_NAME,
        seed=0,
        table_size_m=table_size_m,
        object_set=objects.config.model_dump(mode="json"),
        generator_config={},
        objects=placed,
    )
    return Scene(document=document, models=tuple(models)), objects
