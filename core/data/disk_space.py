"""How much disk a dataset will take, estimated before any scene is made, and the check against free space.

The estimate scales one measurement by the stored bytes per scene before compression: 240 x 240 s1 scenes
labelled by the chameleon gripper took 355 KB per scene on disk (`benchmarks/bench_generate.py`, 20 built-in
objects asked per scene: 354.3 KB on this project's 2-core machine, 355.6 KB on the GPU machine), where their
arrays hold `REFERENCE_RAW_BYTES` bytes uncompressed. A layout with other image sizes or label maps is assumed
to compress alike: its estimate is its own uncompressed bytes times the same ratio. Scenes with more clutter
compress somewhat worse, so the estimate is a guide, not a bound; `generate` refuses only when it exceeds the
free space.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from biggrasp.data.layout import DatasetLayout
from biggrasp.errors import DatasetError

REFERENCE_BYTES_PER_SCENE = 355_000
# Uncompressed bytes of one such scene: depth f32, mask, object ids u16 (7 B/px) + K, T, seed (208 B), and the
# chameleon's labels: mask, direction 3 x f16, quality, step, force_z f16, sealed u8 (14 B/px); 240 x 240 px.
REFERENCE_RAW_BYTES = 240 * 240 * (7 + 14) + 208
COMPRESSION = REFERENCE_BYTES_PER_SCENE / REFERENCE_RAW_BYTES


def raw_scene_bytes(layout: DatasetLayout) -> int:
    """Uncompressed bytes of one scene in the scenes store (the document string not counted)."""
    return layout.height * layout.width * (4 + 1 + 2) + (9 + 16 + 1) * 8


def raw_label_bytes(layout: DatasetLayout, gripper: str) -> int:
    """Uncompressed bytes of one scene's labels of `gripper` (mask and every stored map)."""
    pixels = layout.height * layout.width
    total = pixels  # mask
    for schema in layout.grippers[gripper].maps.values():
        total += pixels * math.prod(schema.leading) * np.dtype(schema.dtype).itemsize
    return total


def estimated_bytes(layout: DatasetLayout, scenes: int, *, grippers: list[str] | None = None, with_scenes: bool = True) -> int:
    """Bytes on disk that `scenes` scenes of `layout` will take: the scenes store (unless `with_scenes` is False)
    and the labels of `grippers` (default every gripper)."""
    raw = (raw_scene_bytes(layout) if with_scenes else 0) + sum(raw_label_bytes(layout, g) for g in (layout.grippers if grippers is None else grippers))
    return math.ceil(raw * COMPRESSION * scenes)


def free_bytes(directory: str | Path) -> int:
    """Free bytes on the file system that holds (or will hold) `directory`."""
    path = Path(directory).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


def _size(n: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n / 1e3:.1f} KB"


def check_free_space(directory: str | Path, layout: DatasetLayout, scenes: int, *, grippers: list[str] | None = None,
                     with_scenes: bool = True) -> int:
    """The estimated bytes of writing `scenes` scenes (see `estimated_bytes`); DatasetError if they exceed the
    free space at `directory`, naming both."""
    needed = estimated_bytes(layout, scenes, grippers=grippers, with_scenes=with_scenes)
    free = free_bytes(directory)
    if needed > free:
        per = needed / max(scenes, 1)
        raise DatasetError(
            f"{directory}: {scenes} scenes need about {_size(needed)} ({per / 1e3:.0f} KB per scene, estimated from "
            f"{REFERENCE_BYTES_PER_SCENE / 1e3:.0f} KB per labelled 240 x 240 scene of the reference measurement), but only {_size(free)} are free there; "
            "free some space or ask for fewer scenes"
        )
    return needed
