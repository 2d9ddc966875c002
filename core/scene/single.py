"""A scene of one mesh standing on the table, for single-grasp experiments (`biggrasp grasp --mesh`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biggrasp.errors import ConfigError
from biggrasp.render.camera import CameraConfig
from biggrasp.scene.scene import Scene

GENERATOR_NAME = "single"


def single_object_scene(mesh: str | Path, scale: float = 1.0, table_size_m: float = 0.35, camera: CameraConfig | None = None) -> Scene:
    """The mesh file as it lies in its file, lowest point on the table (z = 0), centred at the origin in x, y.

    Parameters
    ----------
    mesh : an OBJ/STL/PLY file in metres (checked by `biggrasp.objects.load_mesh`).
    scale : uniform scale factor.
    table_size_m : side of the square table.
    camera : the camera the scene document records (default: `CameraConfig`'s defaults, the paper's 240 px).
    """
    from biggrasp.files import file_sha256
    from biggrasp.objects.model import ObjectSource
    from biggrasp.objects.sets import MeshFolderObjectSet, ObjectSetConfig
    from biggrasp.scene.document import PlacedObject, SceneDocument

    mesh = Path(mesh)
    if not mesh.is_file():
        raise ConfigError(f"--mesh {mesh}: no such file")
    config = ObjectSetConfig.parse({"kind": "folder", "path": str(mesh.resolve().parent), "scales": [scale]})
    model = MeshFolderObjectSet(config).load(ObjectSource(object_set="folder", key=str(mesh.resolve()), sha256=file_sha256(mesh)), scale)
    lo, hi = model.mesh.bounds
    T = np.eye(4)
    T[:3, 3] = (-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2])
    placed = PlacedObject(
        id=1,
        name=model.name,
        source=model.source,
        scale=model.scale,
        pose=T.tolist(),
        mass_kg=model.mass_kg,
        centre_of_mass_m=(T[:3, :3] @ model.centre_of_mass + T[:3, 3]).tolist(),
        layer=1,
        supported_by=[0],
    )
    document = SceneDocument(
        generator=GENERATOR_NAME,
        seed=0,
        table_size_m=table_size_m,
        object_set=config.model_dump(mode="json"),
        generator_config={},
        objects=[placed],
        camera=camera if camera is not None else CameraConfig(),
    )
    return Scene(document=document, models=(model,))
