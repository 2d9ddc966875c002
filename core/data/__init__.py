"""Datasets: one zarr v3 scenes store and one label store per gripper, written shard by shard.

The public API: `DatasetLayout` (``DIR/dataset.json``), `create_dataset`, `write_shard`, `read_scene` /
`DatasetReader`, `verify`, and the manifest queries `finished_shards` / `missing_shards`. Zarr is imported
inside the functions that use it, so ``import biggrasp.data`` stays light.
"""

from biggrasp.data.layout import (
    FORMAT_VERSION,
    DatasetLayout,
    GripperEntry,
    MapSchema,
    gripper_entry,
    map_schemas,
    read_layout,
)
from biggrasp.data.manifest import finished_shards, missing_shards
from biggrasp.data.stores import DatasetReader, SceneRecord, bytes_on_disk, create_dataset, read_scene, verify, write_shard

__all__ = [
    "FORMAT_VERSION",
    "DatasetLayout",
    "DatasetReader",
    "GripperEntry",
    "MapSchema",
    "SceneRecord",
    "bytes_on_disk",
    "create_dataset",
    "finished_shards",
    "gripper_entry",
    "map_schemas",
    "missing_shards",
    "read_layout",
    "read_scene",
    "verify",
    "write_shard",
]
