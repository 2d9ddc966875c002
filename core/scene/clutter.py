"""Stacked clutter (paper section IV-A3): a first layer on the table, further layers dropped on top.

Each object gets a random stable pose (drawn with its resting probability), a random yaw and a random
position; it is lowered until it touches the table or an object below (see `heightmap`), and kept only
if its centre of mass lies over the support polygon of its contacts and it stays on the table. First-
layer objects must land on the free table; later ones are aimed at an object already placed, so piles
form with objects that cover others. An object that finds no admissible placement in
`max_attempts_per_object` tries is left out, so scenes hold *up to* the requested count.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator

from biggrasp.config import Config
from biggrasp.objects.sets import ObjectSet
from biggrasp.render.raycast import MeshBank
from biggrasp.scene.document import PlacedObject, SceneDocument
from biggrasp.scene.heightmap import PoseFootprint, TableHeightField, cached_pose_footprint

GENERATOR_NAME = "stacked"


class ClutterConfig(Config):
    """Settings of the stacked-clutter generator."""

    table_size_m: float = Field(0.35, gt=0.05, le=5.0, description="square table side, metres (paper: 0.35)")
    min_objects: int = Field(10, ge=1, le=500, description="fewest objects to try to place")
    max_objects: int = Field(20, ge=1, le=500, description="most objects (paper: up to 20)")
    first_layer_fraction: float = Field(0.5, gt=0.0, le=1.0, description="share of objects placed on the free table first")
    stack_spread_m: float = Field(0.03, ge=0.0, le=1.0, description="std of later objects' offset from the object they aim at, metres")
    heightmap_cell_m: float = Field(0.0005, ge=0.0001, le=0.005, description="height-field grid spacing, metres")
    clearance_m: float = Field(0.0002, ge=0.0, le=0.005, description="gap left between a dropped object and its support, metres")
    contact_tol_m: float = Field(0.0005, gt=0.0, le=0.01, description="surfaces closer than this count as touching, metres")
    support_margin_m: float = Field(0.002, ge=0.0, le=0.05, description="how far inside the support polygon the mass centre must be, metres")
    max_attempts_per_object: int = Field(30, ge=1, le=10000, description="placement tries before an object is left out")
    slide_steps: int = Field(2, ge=0, le=20, description="times an overhanging object is slid over its contacts' centroid and dropped again")
    # The overhead camera sits at 0.766 m; piles must stay well below it and within a robot's reach.
    max_height_m: float = Field(0.35, gt=0.01, le=2.0, description="no object may reach above this height, metres")

    @model_validator(mode="after")
    def _count_order(self) -> "ClutterConfig":
        if self.min_objects > self.max_objects:
            raise ValueError(f"min_objects ({self.min_objects}) must not exceed max_objects ({self.max_objects})")
        return self


class StackedClutterGenerator:
    """Generates stacked scenes; keeps each (object, resting pose) height map for later scenes.

    Parameters
    ----------
    config : generator settings.
    bank : BVH cache used to ray-cast the height maps (any device).
    """

    def __init__(self, config: ClutterConfig, bank: MeshBank | None = None) -> None:
        self.config = config
        self.bank = bank if bank is not None else MeshBank("cpu")
        self._footprints: dict[tuple[str, int], PoseFootprint] = {}

    def _footprint(self, object_set: ObjectSet, model, pose_index: int) -> PoseFootprint:
        key = (model.key, pose_index)
        fp = self._footprints.get(key)
        if fp is None:
            pose = model.stable_poses[pose_index]
            fp = cached_pose_footprint(self.bank, model, pose, self.config.heightmap_cell_m, object_set.cache_dir)
            self._footprints[key] = fp
        return fp

    def generate(self, object_set: ObjectSet, seed: int) -> SceneDocument:
        """One scene; the same object set, config and seed give the same document bit for bit."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        keys = object_set.keys()
        scales = object_set.config.scales
        table = TableHeightField(cfg.table_size_m, cfg.heightmap_cell_m)
        count = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
        first_layer = max(1, math.ceil(count * cfg.first_layer_fraction))
        half = cfg.table_size_m / 2.0
        placed: list[PlacedObject] = []
        layers = {0: 0}
        for slot in range(count):
            model = object_set.model(keys[int(rng.integers(len(keys)))], float(scales[int(rng.integers(len(scales)))]))
            on_table = slot < first_layer or not placed
            clearance = table.free_distance_m() if on_table else None
            pose_cdf = np.cumsum(model.stable_probabilities)
            pose_cdf /= pose_cdf[-1]
            for _ in range(cfg.max_attempts_per_object):
                pose_index = int(np.searchsorted(pose_cdf, rng.random(), side="right"))
                yaw = float(rng.uniform(0.0, 2.0 * np.pi))
                fp = self._footprint(object_set, model, pose_index)
                # Keep the whole footprint on the table whatever the yaw.
                reach = half - fp.radius_m - 2.0 * cfg.heightmap_cell_m
                if reach <= 0.0:
                    continue
                xy = table.free_spot(rng, clearance, fp.radius_m + 2.0 * cfg.heightmap_cell_m, reach) if on_table else None
                if xy is None:  # an upper-layer object, or no room left on the first layer: stack it
                    target = placed[int(rng.integers(len(placed)))]
                    offset = rng.normal(0.0, cfg.stack_spread_m, size=2)
                    xy = np.clip(np.asarray(target.centre_of_mass_m[:2]) + offset, -reach, reach)
                    found = self._settle(table, fp, yaw, xy, reach, on_table=False)
                else:
                    found = self._settle(table, fp, yaw, xy, reach, on_table=True)
                if found is None:
                    continue
                xy, drop, supports = found
                object_id = len(placed) + 1
                table.place(fp, yaw, xy, drop.z, object_id)
                T = _world_pose(model.stable_poses[pose_index], yaw, xy, drop.z)
                com = T[:3, :3] @ model.centre_of_mass + T[:3, 3]
                layers[object_id] = 1 + max(layers[s] for s in supports)
                placed.append(
                    PlacedObject(
                        id=object_id,
                        name=model.name,
                        source=model.source,
                        scale=model.scale,
                        pose=T.tolist(),
                        mass_kg=model.mass_kg,
                        centre_of_mass_m=com.tolist(),
                        layer=layers[object_id],
                        supported_by=supports,
                    )
                )
                break
        return SceneDocument(
            generator=GENERATOR_NAME,
            seed=seed,
            table_size_m=cfg.table_size_m,
            object_set=object_set.config.model_dump(mode="json"),
            generator_config=cfg.model_dump(mode="json"),
            objects=placed,
        )


    def _settle(self, table: TableHeightField, fp: PoseFootprint, yaw: float, xy: np.ndarray, reach: float, on_table: bool):
        """Drop at xy; if the mass centre overhangs its contacts, slide it over their centroid and drop again.

        Returns (xy, drop, supports) of an admissible rest, or None. The slides mimic the object
        tipping towards its support; each is a fresh drop checked by every rule.
        """
        cfg = self.config
        for _ in range(1 + cfg.slide_steps):
            drop = table.drop(fp, yaw, xy, cfg.clearance_m, cfg.contact_tol_m, cfg.support_margin_m)
            if not drop.inside_table or len(drop.contact_xy) == 0 or drop.z + fp.height_m > cfg.max_height_m:
                return None
            if on_table and drop.supports != (0,):
                return None
            if drop.centre_supported:
                return xy, drop, list(drop.supports)
            xy = np.clip(drop.contact_centroid_xy, -reach, reach)
        return None


def _world_pose(rest: np.ndarray, yaw: float, xy: np.ndarray, z: float) -> np.ndarray:
    """Object -> world: the resting pose, then yaw about the vertical through the mass centre, then (x, y, z)."""
    c, s = math.cos(yaw), math.sin(yaw)
    Y = np.array([[c, -s, 0.0, xy[0]], [s, c, 0.0, xy[1]], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])
    return Y @ rest
