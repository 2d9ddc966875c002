"""The small scene two test modules label with every gripper: 4-6 built-in objects as dropped, 120 x 120 px."""
from __future__ import annotations

from pathlib import Path

SIZE_PX = 120  # half the paper's image over the same table: every gripper labels it in seconds


def small_scene_pipeline(registry, cache_dir: Path):
    """A `ScenePipeline` of 4-6 built-in objects, unsettled, with a SIZE_PX-square camera of the paper's field
    of view, and its `PipelineConfig`. Seed 4 is the scene both modules use."""
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    config = PipelineConfig.parse({
        "objects": {"kind": "builtin", "cache_dir": str(cache_dir)},
        "clutter": {"min_objects": 4, "max_objects": 6},
        "camera": {"width_px": SIZE_PX, "height_px": SIZE_PX, "focal_px": 525.0 * SIZE_PX / 240},
        "settle": {"engine": "none"},
    })
    return ScenePipeline(config, registry), config
