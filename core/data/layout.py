"""The dataset layout: what a dataset directory holds, fixed when it is created.

``DIR/dataset.json`` is a `DatasetLayout`. It fixes the number of scenes N (every array is created
with shape (N, ...) up front), the shard size S (scene i lies in shard i // S; the last shard may be
partial), the image size, the base seed (scene i has seed ``base_seed + i``), the pipeline config that
makes the scenes, and per gripper its spec, plugin version and the storage of each label map. Grippers
added later to the existing scenes (``biggrasp generate --append-gripper``) are listed in ``appended``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, model_validator

from biggrasp.config import Config, format_validation_error
from biggrasp.contact import LabelMaps
from biggrasp.errors import DatasetError
from biggrasp.files import read_text, write_atomic
from biggrasp.limits import MAX_SCENES, MAX_SCENES_PER_SHARD
from biggrasp.maps import MapSpec
from biggrasp.seeds import MAX_SEED

FORMAT_VERSION = "biggrasp.dataset/1"
LAYOUT_FILE = "dataset.json"
SCENES_STORE = "scenes.zarr"
LABELS_DIR = "labels"
MANIFEST_DIR = "manifest"

MapDtype = Literal["float16", "float32", "uint8", "bool", "int32"]


class MapSchema(Config):
    """How one label map is stored: shape per scene (..., H, W), dtype, unit and the error bound."""

    dtype: MapDtype
    unit: str
    leading: list[Annotated[int, Field(ge=1, le=64)]] = Field(default_factory=list, max_length=4, description="axes before (H, W), e.g. [3] for direction")
    max_abs_error: float = Field(0.0, ge=0, le=1.0e4, description="largest |stored - true|; 0 for exact storage")


class GripperEntry(Config):
    """One gripper of a dataset: its resolved spec, the plugin that provides it and its label maps."""

    spec: dict[str, Any]
    plugin: str = Field(description="entry-point name of the plugin that registers the gripper")
    plugin_version: str
    maps: dict[str, MapSchema]

    @model_validator(mode="after")
    def _no_reserved(self) -> "GripperEntry":
        if "mask" in self.maps:
            raise ValueError("a label map may not be called 'mask' (the label mask is stored as its own array)")
        return self


class DatasetLayout(Config):
    """``DIR/dataset.json``: everything fixed when a dataset is created."""

    format: str = FORMAT_VERSION
    height: int = Field(ge=1, le=4096, description="image height in pixels")
    width: int = Field(ge=1, le=4096, description="image width in pixels")
    num_scenes: int = Field(ge=1, le=MAX_SCENES, description="N: arrays are (N, ...) from the start")
    scenes_per_shard: int = Field(64, ge=1, le=MAX_SCENES_PER_SHARD, description="S: one shard file per S scenes per array (64: ~1-4 MB files at 240 px)")
    base_seed: int = Field(0, ge=0, le=MAX_SEED, description="scene i has seed base_seed + i")
    pipeline: dict[str, Any] = Field(description="PipelineConfig.model_dump(mode='json') that makes the scenes")
    grippers: dict[str, GripperEntry]
    appended: list[str] = Field(
        default_factory=list,
        description="grippers added to existing scenes (--append-gripper); each has its own manifest records, manifest/labels-<gripper>/",
    )

    @model_validator(mode="after")
    def _seeds_in_range(self) -> "DatasetLayout":
        if self.base_seed + self.num_scenes - 1 > MAX_SEED:
            raise ValueError(f"base_seed {self.base_seed} + {self.num_scenes - 1} passes the largest seed {MAX_SEED} (2**63 - 1, int64)")
        return self

    @model_validator(mode="after")
    def _appended_known(self) -> "DatasetLayout":
        unknown = [g for g in self.appended if g not in self.grippers]
        if unknown or len(set(self.appended)) != len(self.appended):
            raise ValueError(f"appended must list grippers of the dataset, each once; got {self.appended}")
        return self

    @property
    def base_grippers(self) -> list[str]:
        """The grippers written with the scenes (covered by the base manifest entries), in layout order."""
        return [g for g in self.grippers if g not in self.appended]

    @property
    def num_shards(self) -> int:
        return -(-self.num_scenes // self.scenes_per_shard)

    def shard_of(self, scene: int) -> int:
        self.check_scene(scene)
        return scene // self.scenes_per_shard

    def shard_range(self, shard: int) -> range:
        """The scene indices of `shard`."""
        if not 0 <= shard < self.num_shards:
            raise DatasetError(f"shard {shard} out of range: the dataset has shards 0..{self.num_shards - 1}")
        start = shard * self.scenes_per_shard
        return range(start, min(start + self.scenes_per_shard, self.num_scenes))

    def seed_of(self, scene: int) -> int:
        self.check_scene(scene)
        return self.base_seed + scene

    def check_scene(self, scene: int) -> None:
        if not 0 <= scene < self.num_scenes:
            raise DatasetError(f"scene {scene} out of range: the dataset has scenes 0..{self.num_scenes - 1}")


def layout_fingerprints(layout: DatasetLayout, grippers: list[str] | None = None) -> dict[str, str]:
    """sha256 of the parts of `layout` that decide stored data: ``"scenes"`` (format, image size, N, S, seeds,
    pipeline) and ``"gripper:<name>"`` (spec, plugin, version, map storage) for each of `grippers` (default all).

    Manifest entries record the fingerprints of the layout their writer used, so `verify` can tell data
    written for another layout from data that matches ``dataset.json``.
    """
    import hashlib

    def digest(value: Any) -> str:
        return hashlib.sha256(json.dumps(value, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    data = layout.model_dump(mode="json")
    scenes = {k: data[k] for k in ("format", "height", "width", "num_scenes", "scenes_per_shard", "base_seed", "pipeline")}
    out = {"scenes": digest(scenes)}
    for name in layout.grippers if grippers is None else grippers:
        out[f"gripper:{name}"] = digest(data["grippers"][name])
    return out


def map_schemas(specs: Mapping[str, MapSpec]) -> dict[str, MapSchema]:
    """The storage of declared maps: each `MapSpec`'s on-disk dtype, unit, channels and precision."""
    return {
        name: MapSchema(dtype=spec.storage, unit=spec.unit, leading=list(spec.leading), max_abs_error=spec.precision)
        for name, spec in specs.items()
    }


def gripper_entry(registry, name: str, spec: Config, maps: LabelMaps | Sequence[str] | None = None) -> GripperEntry:
    """A `GripperEntry` for gripper `name` of `registry`: spec, providing plugin and version, map storage.

    The storage of every map comes from the gripper's declared `MapSpec`s for `spec`, never from values.
    `maps` chooses which maps are stored: None the gripper's ``dataset_maps`` (every declared map when it
    has none), or the names given (a `LabelMaps` gives the names of its maps).
    """
    definition = registry.gripper(name)
    declared = definition.maps(spec)
    if maps is None:
        chosen = definition.stored_maps(spec)
    else:
        names = list(maps.maps) if isinstance(maps, LabelMaps) else list(maps)
        unknown = [m for m in names if m not in declared]
        if unknown:
            raise DatasetError(f"gripper {name!r} declares no map {', '.join(map(repr, unknown))}; it declares {', '.join(declared)}")
        chosen = {m: declared[m] for m in names}
    plugin = registry.provider(name)
    return GripperEntry(spec=spec.model_dump(mode="json"), plugin=plugin.name, plugin_version=plugin.version, maps=map_schemas(chosen))


def read_layout(directory: str | Path) -> DatasetLayout:
    """The layout of dataset `directory`; DatasetError if it is not a dataset or of another format version."""
    directory = Path(directory)
    path = directory / LAYOUT_FILE
    if not path.is_file():
        raise DatasetError(f"{directory}: not a biggrasp dataset (no {LAYOUT_FILE})")
    try:
        data = json.loads(read_text(path, DatasetError, "the dataset layout"))
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: cannot read the dataset layout (invalid JSON: {err})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: not a biggrasp dataset layout (expected a JSON object)")
    found = data.get("format")
    if found != FORMAT_VERSION:
        raise DatasetError(f"{directory}: dataset format {found!r}, but this biggrasp reads {FORMAT_VERSION!r}")
    try:
        return DatasetLayout.model_validate(data)
    except ValidationError as err:
        raise DatasetError(f"{path}: " + format_validation_error(err, "DatasetLayout")) from None


def write_json_atomic(path: Path, data: Any) -> None:
    """Write `data` as JSON to `path` whole or not at all (`biggrasp.files.write_atomic`: a temporary name beside
    it, fsynced, renamed over it, the folder fsynced); a write that fails midway leaves the old file."""

    def write(tmp: Path) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1, sort_keys=True)

    write_atomic(path, write)

