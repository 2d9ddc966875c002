"""The scene document: a small JSON record from which any later stage rebuilds a scene exactly."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator

from biggrasp.config import Config, format_validation_error
from biggrasp.errors import SceneError
from biggrasp.files import read_text, write_atomic
from biggrasp.objects.model import ObjectSource
from biggrasp.render.camera import CameraConfig
from biggrasp.seeds import MAX_SEED

SCENE_FORMAT = "biggrasp.scene/1"


class Settling(Config):
    """How an object moved while the pile settled (see `biggrasp.scene.settle`)."""

    drop_id: int = Field(ge=1, description="its id in the dropped pile, before settling renumbered the objects")
    displacement_m: float = Field(ge=0.0, description="distance its mass centre moved, metres")
    rotation_rad: float = Field(ge=0.0, le=math.pi, description="angle of its rotation, radians")


class PlacedObject(Config):
    """One object of a scene, in the world frame (table plane z = 0, metres)."""

    id: int = Field(ge=1, le=65535, description="object id, also its value in rendered object-id images (uint16)")
    name: str
    source: ObjectSource
    scale: float = Field(gt=0, le=10.0, description="uniform scale of the source mesh (object sets allow 0.05 to 10)")
    pose: list[list[float]] = Field(description="(4, 4) row-major rigid transform object -> world, metres")
    mass_kg: float = Field(gt=0, le=1.0e4, description="kg; a 1 m cube of steel is 7.9e3 kg")
    centre_of_mass_m: list[float] = Field(min_length=3, max_length=3, description="world frame, metres")
    layer: int = Field(ge=1, le=65535, description="1 = rests on the table only, n = rests on an object of layer n - 1")
    supported_by: list[Annotated[int, Field(ge=0, le=65535)]] = Field(description="ids of what it rests on; 0 is the table")
    settling: Settling | None = Field(None, description="motion while settling; None in scenes that were not settled")

    @field_validator("pose")
    @classmethod
    def _rigid(cls, pose: list[list[float]]) -> list[list[float]]:
        T = np.asarray(pose, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("pose must be a finite 4 x 4 matrix")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("pose must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
        return pose

    @property
    def T(self) -> np.ndarray:
        return np.asarray(self.pose, dtype=np.float64)


class RemovedObject(Config):
    """An object of the dropped pile that settling removed."""

    drop_id: int = Field(ge=1, description="its id in the dropped pile")
    name: str
    reason: str = Field(description="'left the table', or reaching over its edge at rest or at the time limit")
    time_s: float = Field(ge=0.0, description="simulated time of the removal, seconds")


class SettleRecord(Config):
    """What settled a scene: engine, its version and parameters, and how the simulation ended."""

    engine: str = Field(description="physics engine, e.g. 'physx'")
    engine_version: str
    parameters: dict[str, Any] = Field(description="the resolved SettleConfig")
    simulated_s: float = Field(ge=0.0, description="simulated time, seconds")
    steps: int = Field(ge=0)
    at_rest: bool = Field(description="every body came to rest before the time limit")
    moving: int = Field(ge=0, description="bodies not at rest at the end")
    removed: list[RemovedObject] = Field(default_factory=list)


class SceneDocument(Config):
    """Everything needed to reproduce a scene: objects (source, scale, pose), generator and seed."""

    format: Literal["biggrasp.scene/1"] = SCENE_FORMAT
    generator: str = Field(description="registered scene generator that made it")
    seed: int = Field(ge=0, le=MAX_SEED)
    table_size_m: float = Field(gt=0, le=5.0, description="side of the square table at z = 0")
    object_set: dict[str, Any] = Field(description="resolved ObjectSetConfig of the objects")
    generator_config: dict[str, Any] = Field(description="resolved config of the generator")
    objects: list[PlacedObject]
    settle: SettleRecord | None = Field(None, description="how the pile was settled; None for the drop poses")
    camera: CameraConfig | None = Field(
        None, description="the overhead camera the scene was made to be seen with; None in documents that predate it"
    )

    def camera_config(self) -> CameraConfig:
        """The camera the scene was made with, or for a document without one the default camera sized to
        its table (240 px per 0.35 m, the paper's scale)."""
        if self.camera is not None:
            return self.camera
        side = round(240 * self.table_size_m / 0.35)
        return CameraConfig(width_px=side, height_px=side)

    def to_json(self) -> str:
        """Pretty JSON; floats are written with repr, so they read back bit for bit."""
        return self.model_dump_json(indent=1)

    def save(self, path: str | Path) -> Path:
        """Write the document to `path` (its folder is made); whole or not at all (`write_atomic`), so an
        interrupted rewrite leaves the document that was there."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = self.to_json()
        return write_atomic(path, lambda tmp: tmp.write_text(text))

    @classmethod
    def load(cls, path: str | Path) -> "SceneDocument":
        """Read a scene file; any problem is a `SceneError` naming the file."""
        path = Path(path)
        text = read_text(path, SceneError, "scene file")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise SceneError(f"{path}: not a scene document (invalid JSON: {err})") from None
        if not isinstance(data, dict) or data.get("format") != SCENE_FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise SceneError(f"{path}: not a scene document (format {found!r}, expected {SCENE_FORMAT!r})")
        try:
            return cls.model_validate(data)
        except ValidationError as err:
            raise SceneError(f"{path}: " + format_validation_error(err, cls.__name__)) from None
