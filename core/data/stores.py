"""Zarr v3 scene and label stores: create, write whole shards, read scenes, verify every chunk.

Layout of a dataset directory (see ``docs/datasets.md``)::

    DIR/dataset.json            DatasetLayout (format "biggrasp.dataset/1")
    DIR/scenes.zarr             depth, mask, object_ids, K, T_world_camera, seed, document
    DIR/labels/<gripper>.zarr   mask and one array per label map of that gripper
    DIR/manifest/shard-*.json   one entry per finished shard, with the sha256 of its files
    DIR/manifest/labels-<gripper>/shard-*.json
                                per gripper appended to existing scenes: one record per finished shard

Every array has chunks of one scene and zarr v3 sharding with S scenes per shard along axis 0, so
shard k of an array is one file and writers of different shards never touch the same file. Inner
chunks are zstd-compressed and end with a CRC32C checksum, so zarr itself refuses a corrupt chunk.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.data.layout import (
    FORMAT_VERSION,
    LABELS_DIR,
    LAYOUT_FILE,
    MANIFEST_DIR,
    SCENES_STORE,
    DatasetLayout,
    GripperEntry,
    MapSchema,
    layout_fingerprints,
    read_layout,
    write_json_atomic,
)
from biggrasp.data.lock import BREAK_FILE, LOCK_FILE
from biggrasp.data.manifest import entry_path, read_entry, record_shard, records_dir
from biggrasp.errors import DatasetError
from biggrasp.files import fsync_folder

ZSTD_LEVEL = 3  # zstd's default: ~3x faster to write than level 9 for a few % more bytes on depth images
_UINT16_MAX = np.iinfo(np.uint16).max

# A shard write: (seed, SceneDocument, RenderedView, {gripper: LabelMaps}) per scene of the shard.
ShardScene = tuple[int, Any, Any, dict[str, LabelMaps]]


class SceneRecord(NamedTuple):
    """One scene read back from a dataset.

    document : SceneDocument.
    depth : (H, W) float32, clean depth in metres along the optical axis, 0 where nothing is hit.
    mask : (H, W) bool, True on objects.
    object_ids : (H, W) uint16, 0 for the table, k for object k of the document.
    K : (3, 3) float64 camera intrinsics, pixels.
    T_world_camera : (4, 4) float64 camera -> world, metres.
    labels : gripper -> LabelMaps with the maps in their stored dtypes (float16 maps within the bound in
        the store attributes) and units.
    """

    document: Any
    depth: np.ndarray
    mask: np.ndarray
    object_ids: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    labels: dict[str, LabelMaps]


def scene_arrays(layout: DatasetLayout) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Array name -> (dtype, per-scene shape) of the scenes store."""
    hw = (layout.height, layout.width)
    return {
        "depth": ("float32", hw),
        "mask": ("bool", hw),
        "object_ids": ("uint16", hw),
        "K": ("float64", (3, 3)),
        "T_world_camera": ("float64", (4, 4)),
        "seed": ("int64", ()),
        "document": ("str", ()),
    }


def label_arrays(layout: DatasetLayout, entry: GripperEntry) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Array name -> (dtype, per-scene shape) of a gripper's label store."""
    hw = (layout.height, layout.width)
    arrays = {"mask": ("bool", hw)}
    for name, schema in entry.maps.items():
        arrays[name] = (schema.dtype, (*schema.leading, *hw))
    return arrays


def store_arrays(layout: DatasetLayout) -> dict[str, dict[str, tuple[str, tuple[int, ...]]]]:
    """Store path relative to DIR -> its arrays."""
    stores = {SCENES_STORE: scene_arrays(layout)}
    for gripper, entry in layout.grippers.items():
        stores[f"{LABELS_DIR}/{gripper}.zarr"] = label_arrays(layout, entry)
    return stores


def shard_file(store: str, array: str, ndim: int, shard: int) -> str:
    """Path, relative to DIR, of the file that holds `shard` of an array (default v3 chunk keys)."""
    return "/".join([store, array, "c", str(shard), *("0" * (ndim - 1))])


def shard_file_problem(directory: Path, rel: str) -> str | None:
    """Why the shard file `rel` of the dataset in `directory` cannot hold its scenes, or None when it is there.

    Missing, or empty (0 bytes: a copy or a crash that left the name without its data); zarr reads both as
    an unwritten shard, every value its fill value (depth 0, no labels), without an error. Every shard file
    biggrasp writes exists and holds at least its shard index and checksum, all-zero ones included.
    """
    try:
        size = (directory / rel).stat().st_size
    except FileNotFoundError:
        return f"shard file {rel} is missing"
    if size == 0:
        return f"shard file {rel} is empty (0 bytes)"
    return None


# ---------------------------------------------------------------------------------------------- create


def create_dataset(directory: str | Path, layout: DatasetLayout) -> DatasetLayout:
    """Create the stores of `layout` in `directory`, or open it if it holds a dataset of the same layout.

    A directory holding a dataset with another layout (other grippers, spec, scene count...) is refused
    with the differences; a non-empty directory that is not a dataset is refused. `dataset.json` is
    written last, so a creation interrupted before it is simply redone.
    """
    directory = Path(directory)
    if (directory / LAYOUT_FILE).exists():
        existing = read_layout(directory)
        differences = _differences(existing.model_dump(mode="json"), layout.model_dump(mode="json"))
        if differences:
            new = sorted(set(layout.grippers) - set(existing.grippers))
            hint = (f"; to add gripper{'s' if len(new) > 1 else ''} {', '.join(new)} to the existing scenes, pass --append-gripper "
                    "(plan_dataset(..., append=True))") if new else ""
            raise DatasetError(f"{directory}: holds a dataset of another layout; refusing to mix them ({'; '.join(differences)}){hint}")
        return existing
    _check_gripper_names(layout.grippers)
    ours = {SCENES_STORE, LABELS_DIR, MANIFEST_DIR, LOCK_FILE, BREAK_FILE}
    if directory.exists():
        if not directory.is_dir():
            raise DatasetError(f"{directory}: exists and is not a directory")
        others = sorted(p.name for p in directory.iterdir() if p.name not in ours)
        if others:
            raise DatasetError(f"{directory}: not empty and not a biggrasp dataset (no {LAYOUT_FILE}; holds {', '.join(others[:5])})")
    directory.mkdir(parents=True, exist_ok=True)
    (directory / LABELS_DIR).mkdir(exist_ok=True)
    (directory / MANIFEST_DIR).mkdir(exist_ok=True)
    for stale in (directory / MANIFEST_DIR).iterdir():  # only possible from an interrupted creation
        stale.unlink()
    if layout.appended:
        raise DatasetError("a new dataset has no appended grippers; append them to an existing one (append_grippers)")
    _create_stores(directory, layout, store_arrays(layout))
    write_json_atomic(directory / LAYOUT_FILE, layout.model_dump(mode="json"))
    return layout


def append_grippers(directory: str | Path, layout: DatasetLayout) -> DatasetLayout:
    """Add the grippers of `layout` that the dataset in `directory` lacks, as appended grippers.

    `layout` must equal the existing layout except for the new grippers (same N, S, seeds, image size and
    pipeline, every existing gripper's entry unchanged); otherwise DatasetError lists the differences.
    Creates the new label stores and their manifest folders, then rewrites ``dataset.json`` atomically with
    the new entries listed in ``appended`` (so an append interrupted before it is simply redone). The
    existing stores and manifest entries are not touched. Returns the new layout.
    """
    directory = Path(directory)
    existing = read_layout(directory)
    new = [g for g in layout.grippers if g not in existing.grippers]
    requested = layout.model_dump(mode="json")
    kept = {**requested, "grippers": {g: e for g, e in requested["grippers"].items() if g in existing.grippers}, "appended": existing.appended}
    differences = _differences(existing.model_dump(mode="json"), kept)
    if differences:
        raise DatasetError(f"{directory}: holds a dataset of another layout; --append-gripper only adds new grippers, refusing ({'; '.join(differences)})")
    if not new:
        raise DatasetError(f"{directory}: no gripper to append: {', '.join(layout.grippers)} already in the dataset")
    _check_gripper_names(new)
    grippers = {**existing.grippers, **{g: layout.grippers[g] for g in new}}
    result = DatasetLayout.model_validate({**existing.model_dump(mode="json"), "grippers": {g: e.model_dump(mode="json") for g, e in grippers.items()},
                                           "appended": [*existing.appended, *new]})
    stores = store_arrays(result)
    _create_stores(directory, result, {f"{LABELS_DIR}/{g}.zarr": stores[f"{LABELS_DIR}/{g}.zarr"] for g in new})
    for gripper in new:
        folder = records_dir(directory, gripper)
        folder.mkdir(exist_ok=True)
        for stale in folder.iterdir():  # only possible from an interrupted append
            stale.unlink()
    fsync_folder(directory / MANIFEST_DIR, required=True)
    write_json_atomic(directory / LAYOUT_FILE, result.model_dump(mode="json"))
    return result


def _check_gripper_names(grippers) -> None:
    for gripper in grippers:
        if not gripper or "/" in gripper or gripper.startswith("."):
            raise DatasetError(f"gripper name {gripper!r} cannot name a label store")


def _create_stores(directory: Path, layout: DatasetLayout, stores: dict[str, dict[str, tuple[str, tuple[int, ...]]]]) -> None:
    """Create (or recreate, empty) the zarr stores `stores` of `layout` in `directory`."""
    import zarr
    from zarr.codecs import Crc32cCodec, ZstdCodec

    N, S = layout.num_scenes, layout.scenes_per_shard
    for store, arrays in stores.items():
        group = zarr.open_group(str(directory / store), mode="w", zarr_format=3, attributes=_store_attributes(layout, store))
        for name, (dtype, shape) in arrays.items():
            group.create_array(
                name,
                shape=(N, *shape),
                dtype=dtype,
                chunks=(1, *shape),
                shards=(S, *shape),
                compressors=[ZstdCodec(level=ZSTD_LEVEL), Crc32cCodec()],
                fill_value="" if dtype == "str" else 0,
            )


def _store_attributes(layout: DatasetLayout, store: str) -> dict[str, Any]:
    common = {"format": FORMAT_VERSION, "num_scenes": layout.num_scenes, "scenes_per_shard": layout.scenes_per_shard, "base_seed": layout.base_seed}
    if store == SCENES_STORE:
        return {
            **common,
            "units": {"depth": "m", "K": "px", "T_world_camera": "m", "object_ids": "1", "seed": "1"},
            "document": "SceneDocument JSON (biggrasp.scene/1), one variable-length UTF-8 string per scene",
        }
    gripper = store[len(LABELS_DIR) + 1 : -len(".zarr")]
    entry = layout.grippers[gripper]
    return {
        **common,
        "gripper": gripper,
        "spec": entry.spec,
        "plugin": entry.plugin,
        "plugin_version": entry.plugin_version,
        "maps": {name: schema.model_dump(mode="json") for name, schema in entry.maps.items()},
        "units": {name: schema.unit for name, schema in entry.maps.items()},
        "float16_bounds": {name: schema.max_abs_error for name, schema in entry.maps.items() if schema.dtype == "float16"},
    }


def _differences(a: Any, b: Any, where: str = "", limit: int = 6) -> list[str]:
    """Paths where the existing layout `a` and the requested layout `b` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        if where == "grippers" and set(a) != set(b):
            return [f"grippers: dataset has {sorted(a)}, this run {sorted(b)}"]
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key), b.get(key), f"{where}.{key}" if where else key, limit)
        return out[:limit]
    if a != b:
        return [f"{where}: dataset has {a!r}, this run {b!r}"]
    return []


# ---------------------------------------------------------------------------------------------- write


def _writer_layout(directory: Path, used: DatasetLayout | None, parts: list[str], what: str) -> tuple[DatasetLayout, dict[str, str]]:
    """The dataset's layout, and the fingerprints of `parts` that the manifest entry records.

    `used` is the layout the data was made with (None: the dataset's); if its `parts` differ from the
    dataset's ``dataset.json`` (another writer changed it meanwhile), DatasetError: nothing is written.
    """
    current = read_layout(directory)
    fingerprints = layout_fingerprints(current, [p.partition(":")[2] for p in parts if p.startswith("gripper:")])
    if used is not None:
        own = layout_fingerprints(used, [p.partition(":")[2] for p in parts if p.startswith("gripper:") and p.partition(":")[2] in used.grippers])
        if own != fingerprints:
            differences = _differences(current.model_dump(mode="json"), used.model_dump(mode="json"))
            raise DatasetError(f"{directory}: refusing to write {what}: its data was made for another layout than dataset.json now holds "
                               f"({'; '.join(differences) or 'grippers differ'})")
    return current, fingerprints


def write_shard(directory: str | Path, shard: int, scenes: Sequence[ShardScene], layout: DatasetLayout | None = None) -> None:
    """Write every array of `shard` whole, then record the shard in the manifest.

    Parameters
    ----------
    scenes : one (seed, SceneDocument, RenderedView, {gripper: LabelMaps}) per scene of the shard, in
        order; the seeds must be ``base_seed + i`` and the grippers the layout's `base_grippers` (an
        appended gripper's labels are written by `write_labels`, after this).
    layout : the layout the scenes and labels were made with (a `ShardGenerator`'s); refused unless its
        scenes part and base grippers equal ``dataset.json``'s. The manifest entry records their fingerprints.

    Raises DatasetError naming the scene and shard when an input does not fit the layout, including a value
    that the map's storage cannot hold within its bound. Rewriting a finished shard first removes its
    manifest entry, so an interrupted rewrite leaves it missing, never stale.
    """
    directory = Path(directory)
    base = read_layout(directory).base_grippers
    layout, fingerprints = _writer_layout(directory, layout, ["scenes", *(f"gripper:{g}" for g in base)], f"shard {shard}")
    if layout.base_grippers != base:
        raise DatasetError(f"{directory}: refusing to write shard {shard}: dataset.json changed while it was written")
    scene_range = layout.shard_range(shard)
    if len(scenes) != len(scene_range):
        raise DatasetError(f"{directory}: shard {shard} holds scenes {scene_range.start}..{scene_range.stop - 1} ({len(scene_range)}), got {len(scenes)}")
    data = _shard_arrays(layout, shard, scene_range, scenes)
    old_entry = entry_path(directory, shard)
    if old_entry.exists():
        old_entry.unlink()
        fsync_folder(old_entry.parent, required=True)
    files = _write_arrays(directory, shard, scene_range, data)
    record_shard(directory, shard, scene_range, files, grippers=layout.base_grippers, layout=fingerprints)


def write_labels(directory: str | Path, shard: int, gripper: str, labels: Sequence[LabelMaps], layout: DatasetLayout | None = None) -> None:
    """Write appended gripper `gripper`'s label arrays of `shard` whole, then its own manifest record.

    `labels` holds one LabelMaps per scene of the shard, in order. The shard's base entry must exist (the
    labels belong to its stored scenes); nothing but the gripper's label store and record is written.
    Like `write_shard`, any previous record is removed first, so an interrupted rewrite leaves it missing.
    `layout` is the layout the labels were made with, checked against ``dataset.json`` as in `write_shard`.
    """
    directory = Path(directory)
    if layout is not None and gripper not in layout.grippers:
        raise DatasetError(f"{directory}: {gripper!r} is not a gripper of the layout its labels were made with")
    appended = read_layout(directory).appended
    if gripper not in appended:
        raise DatasetError(f"{directory}: {gripper!r} is not an appended gripper of the dataset (appended: {', '.join(appended) or 'none'})")
    layout, fingerprints = _writer_layout(directory, layout, ["scenes", f"gripper:{gripper}"], f"gripper {gripper!r}'s labels of shard {shard}")
    scene_range = layout.shard_range(shard)
    if read_entry(directory, shard) is None:
        raise DatasetError(f"{directory}: shard {shard}: its scenes are not written yet; cannot add gripper {gripper!r}'s labels")
    if len(labels) != len(scene_range):
        raise DatasetError(f"{directory}: shard {shard} holds scenes {scene_range.start}..{scene_range.stop - 1} ({len(scene_range)}), got {len(labels)} labels")
    cols = {"mask": [], **{m: [] for m in layout.grippers[gripper].maps}}
    for i, maps in zip(scene_range, labels):
        _add_labels(cols, layout, gripper, maps, f"scene {i} (shard {shard})")
    data = {f"{LABELS_DIR}/{gripper}.zarr": {name: np.stack(col) for name, col in cols.items()}}
    old_entry = entry_path(directory, shard, gripper)
    if old_entry.exists():
        old_entry.unlink()
        fsync_folder(old_entry.parent, required=True)
    files = _write_arrays(directory, shard, scene_range, data)
    record_shard(directory, shard, scene_range, files, gripper=gripper, layout=fingerprints)


def _write_arrays(directory: Path, shard: int, scene_range: range, data: dict[str, dict[str, np.ndarray]]) -> dict[str, str]:
    """Write the arrays `data` (store -> name -> values) of `shard` whole; the sha256 of each shard file."""
    import zarr

    files: dict[str, str] = {}
    with zarr.config.set({"array.write_empty_chunks": True}):  # every shard file exists, even all-zero ones
        for store, arrays in data.items():
            for name, values in arrays.items():
                array = zarr.open_array(str(directory / store / name), mode="r+", zarr_format=3)
                rel = shard_file(store, name, array.ndim, shard)
                # zarr 3.1.6 merges even a whole-shard write into the existing shard file (read-modify-write),
                # so a file left half-written by a killed writer must go first.
                (directory / rel).unlink(missing_ok=True)
                array[scene_range.start : scene_range.stop] = values
                files[rel] = _sync_and_hash(directory, rel)
    return files


def _add_labels(cols: dict[str, list], layout: DatasetLayout, gripper: str, maps: LabelMaps, where: str) -> None:
    """Validate one scene's labels of `gripper` and append them, in storage dtypes, to `cols`."""
    hw = (layout.height, layout.width)
    entry = layout.grippers[gripper]
    if maps.mask.shape != hw:
        raise DatasetError(f"{where}: gripper {gripper!r} mask is {maps.mask.shape}, expected {hw}")
    if set(maps.maps) != set(entry.maps):
        raise DatasetError(f"{where}: gripper {gripper!r} gave maps {sorted(maps.maps)}, the dataset has {sorted(entry.maps)}")
    cols["mask"].append(maps.mask)
    for name, schema in entry.maps.items():
        cols[name].append(_encode(maps.maps[name], schema, f"{where}: gripper {gripper!r} map {name!r}", (*schema.leading, *hw)))


def _shard_arrays(layout: DatasetLayout, shard: int, scene_range: range, scenes: Sequence[ShardScene]) -> dict[str, dict[str, np.ndarray]]:
    """Validate the inputs and stack them into the arrays of each store, in storage dtypes."""
    hw = (layout.height, layout.width)
    scene_cols: dict[str, list] = {name: [] for name in scene_arrays(layout)}
    base = layout.base_grippers
    label_cols: dict[str, dict[str, list]] = {g: {"mask": [], **{m: [] for m in layout.grippers[g].maps}} for g in base}
    for i, (seed, document, view, labels) in zip(scene_range, scenes):
        where = f"scene {i} (shard {shard})"
        if seed != layout.seed_of(i):
            raise DatasetError(f"{where}: seed {seed}, but the layout gives scene {i} seed {layout.seed_of(i)}")
        if document.seed != seed:
            raise DatasetError(f"{where}: its scene document has seed {document.seed}, expected {seed}")
        if view.depth.shape != hw:
            raise DatasetError(f"{where}: view is {view.depth.shape}, the dataset stores {hw}")
        if set(labels) != set(base):
            extra = f" (appended: {', '.join(layout.appended)}, written by write_labels)" if layout.appended else ""
            raise DatasetError(f"{where}: labels for grippers {sorted(labels)}, the dataset's scenes have {sorted(base)}{extra}")
        ids = np.asarray(view.object_ids)
        if ids.size and (ids.min() < 0 or ids.max() > _UINT16_MAX):
            raise DatasetError(f"{where}: object ids outside 0..{_UINT16_MAX} cannot be stored as uint16")
        scene_cols["depth"].append(np.asarray(view.depth, dtype=np.float32))
        scene_cols["mask"].append(np.asarray(view.mask, dtype=bool))
        scene_cols["object_ids"].append(ids.astype(np.uint16))
        scene_cols["K"].append(np.asarray(view.camera.K, dtype=np.float64))
        scene_cols["T_world_camera"].append(np.asarray(view.camera.T_world_camera, dtype=np.float64))
        scene_cols["seed"].append(seed)
        scene_cols["document"].append(document.to_json())
        for gripper in base:
            _add_labels(label_cols[gripper], layout, gripper, labels[gripper], where)
    out = {SCENES_STORE: {name: np.asarray(col, dtype=object) if name == "document" else np.stack(col) for name, col in scene_cols.items()}}
    for gripper, cols in label_cols.items():
        out[f"{LABELS_DIR}/{gripper}.zarr"] = {name: np.stack(col) for name, col in cols.items()}
    return out


def _encode(values: np.ndarray, schema: MapSchema, where: str, shape: tuple[int, ...]) -> np.ndarray:
    """`values` in the storage dtype of `schema`, refusing any loss beyond its bound."""
    values = np.asarray(values)
    if values.shape != shape:
        raise DatasetError(f"{where}: shape {values.shape}, expected {shape}")
    stored = values.astype(schema.dtype)
    if schema.dtype in ("uint8", "bool") or schema.max_abs_error == 0:
        if not np.array_equal(stored.astype(values.dtype), values):
            raise DatasetError(f"{where}: values not exactly representable as {schema.dtype} (e.g. {values.flat[np.flatnonzero(stored.astype(values.dtype) != values)[0]]!r})")
        return stored
    error = np.abs(stored.astype(np.float64) - values.astype(np.float64))
    worst = float(error.max()) if error.size else 0.0
    if not worst <= schema.max_abs_error:  # also catches NaN and float16 overflow to inf
        raise DatasetError(f"{where}: {schema.dtype} storage would change a value by {worst:.3g} {schema.unit} (bound {schema.max_abs_error:g}); "
                           f"the largest value is {float(np.nanmax(np.abs(values))):.6g}; store this map as float32")
    return stored


def _sync_and_hash(directory: Path, rel: str) -> str:
    """fsync a freshly written shard file and the folders above it; sha256 of its bytes as read back."""
    path = directory / rel
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
        os.fsync(f.fileno())
    folder = path.parent
    while folder != directory:
        fsync_folder(folder, required=True)
        folder = folder.parent
    return digest


# ---------------------------------------------------------------------------------------------- read


class DatasetReader:
    """Reads scenes of a dataset, opening its arrays once (for data loaders that read many scenes)."""

    def __init__(self, directory: str | Path) -> None:
        import zarr

        self.directory = Path(directory)
        self.layout = read_layout(self.directory)
        self._stores = store_arrays(self.layout)
        self._arrays: dict[tuple[str, str], Any] = {}
        self.attributes: dict[str, dict[str, Any]] = {}  # store -> its recorded attributes (format, spec, maps ...)
        for store, arrays in self._stores.items():
            try:
                group = zarr.open_group(str(self.directory / store), mode="r", zarr_format=3)
                self.attributes[store] = dict(group.attrs)
                found = group.attrs.get("format")
                if found != FORMAT_VERSION:
                    raise DatasetError(f"{self.directory}: store {store} has format {found!r}, but this biggrasp reads {FORMAT_VERSION!r}")
                for name in arrays:
                    if not (self.directory / store / name / "zarr.json").is_file():
                        raise DatasetError(f"{self.directory}: store {store}: array {name!r} is missing (no {store}/{name}/zarr.json)")
                    self._arrays[store, name] = group[name]
            except DatasetError:
                raise
            except Exception as err:  # noqa: BLE001 - zarr raises many types; all mean an unreadable store
                raise DatasetError(f"{self.directory}: store {store} cannot be opened ({type(err).__name__}: {err})") from None
        self._finished: set[tuple[int, str | None]] = set()

    def read_scene(self, i: int, grippers: Sequence[str] | None = None) -> SceneRecord:
        """Scene `i` with the labels of `grippers` (default: every gripper of the dataset).

        DatasetError naming the scene, shard, store and array when it is unwritten or corrupt; naming the
        gripper when the shard is not finished for an appended gripper asked for (pass `grippers` to read
        the others meanwhile).
        """
        from biggrasp.scene.document import SceneDocument

        shard = self.layout.shard_of(i)
        wanted = list(self.layout.grippers) if grippers is None else list(grippers)
        unknown = [g for g in wanted if g not in self.layout.grippers]
        if unknown:
            raise DatasetError(f"{self.directory}: no gripper {', '.join(map(repr, unknown))}; the dataset has {', '.join(self.layout.grippers)}")
        if (shard, None) not in self._finished:
            if read_entry(self.directory, shard) is None:
                raise DatasetError(f"{self.directory}: scene {i} (shard {shard}) is not written yet (shard {shard} is not in the manifest)")
            self._finished.add((shard, None))
        for gripper in wanted:
            if gripper in self.layout.appended and (shard, gripper) not in self._finished:
                if read_entry(self.directory, shard, gripper) is None:
                    raise DatasetError(f"{self.directory}: scene {i} (shard {shard}): labels of appended gripper {gripper!r} are not written yet "
                                       f"(no record {entry_path(self.directory, shard, gripper).relative_to(self.directory)})")
                self._finished.add((shard, gripper))
        stores = {SCENES_STORE, *(f"{LABELS_DIR}/{g}.zarr" for g in wanted)}
        values: dict[tuple[str, str], np.ndarray] = {}
        for (store, name), array in self._arrays.items():
            if store not in stores:
                continue
            problem = shard_file_problem(self.directory, shard_file(store, name, array.ndim, shard))
            if problem is not None:
                raise DatasetError(f"{self.directory}: {store}/{name}: scene {i} (shard {shard}): {problem}")
            try:
                values[store, name] = np.asarray(array[i])
            except Exception as err:  # noqa: BLE001 - a CRC32C mismatch is a ValueError, a truncated file others
                raise DatasetError(f"{self.directory}: {store}/{name}: scene {i} (shard {shard}) is corrupt ({type(err).__name__}: {err})") from None
        try:
            document = SceneDocument.model_validate_json(str(values[SCENES_STORE, "document"]))
        except Exception as err:  # noqa: BLE001 - pydantic ValidationError or SceneError
            raise DatasetError(f"{self.directory}: {SCENES_STORE}/document: scene {i} (shard {shard}) does not parse ({err})") from None
        labels = {}
        for gripper in wanted:
            entry = self.layout.grippers[gripper]
            store = f"{LABELS_DIR}/{gripper}.zarr"
            labels[gripper] = LabelMaps(
                mask=values[store, "mask"],
                maps={name: values[store, name] for name in entry.maps},
                units={name: schema.unit for name, schema in entry.maps.items()},
            )
        s = SCENES_STORE
        return SceneRecord(document, values[s, "depth"], values[s, "mask"], values[s, "object_ids"], values[s, "K"], values[s, "T_world_camera"], labels)


def read_scene(directory: str | Path, i: int, grippers: Sequence[str] | None = None) -> SceneRecord:
    """Scene `i` of the dataset in `directory` (see `DatasetReader.read_scene`)."""
    return DatasetReader(directory).read_scene(i, grippers)


# ---------------------------------------------------------------------------------------------- verify


def verify(directory: str | Path) -> list[str]:
    """Every problem of the dataset, one line each naming the store, array and scene/shard; [] when sound.

    Checks the layout and format version; that every store's recorded attributes (for a label store: the
    gripper, its spec, plugin, version and map storage) equal ``dataset.json``; that every shard is in the
    manifest (and, for each appended gripper, has that gripper's record, naming the gripper otherwise) and was
    written for the layout ``dataset.json`` holds (the fingerprints its entry records); that every shard file
    the manifest lists exists with the recorded sha256, and that every chunk of every array decodes (zarr's
    CRC32C per chunk). Reads the whole dataset once.
    """
    directory = Path(directory)
    try:
        reader = DatasetReader(directory)
    except DatasetError as err:
        return [str(err)]
    layout = reader.layout
    problems: list[str] = _attribute_problems(directory, layout, reader.attributes)
    current = layout_fingerprints(layout)

    def check_fingerprints(entry: dict[str, Any], span: str, store: str | None = None) -> None:
        recorded = entry.get("layout")
        if not isinstance(recorded, dict):
            return  # written before entries recorded their layout
        wrong = sorted(part for part, digest in recorded.items() if current.get(part) != digest)
        if wrong:
            where = f"{directory}: {store}: {span}" if store else f"{directory}: {span}"
            named = " and ".join("the scenes" if w == "scenes" else f"gripper {w.partition(':')[2]!r}" for w in wrong)
            problems.append(f"{where}: written for another layout than dataset.json holds (its recorded fingerprint of {named} differs)")

    for shard in range(layout.num_shards):
        scene_range = layout.shard_range(shard)
        span = f"shard {shard} (scenes {scene_range.start}..{scene_range.stop - 1})"
        try:
            entry = read_entry(directory, shard)
        except DatasetError as err:
            problems.append(str(err))
            continue
        if entry is None:
            problems.append(f"{directory}: {span}: not finished (no manifest entry)")
            continue
        covered = entry.get("grippers")
        if covered is not None and set(covered) != set(layout.base_grippers):
            problems.append(f"{directory}: {span}: manifest entry covers grippers {sorted(covered)}, the dataset's scenes have {sorted(layout.base_grippers)}")
        check_fingerprints(entry, span)
        entries: dict[str, dict[str, Any] | None] = {}
        for gripper in layout.appended:
            store = f"{LABELS_DIR}/{gripper}.zarr"
            try:
                entries[store] = read_entry(directory, shard, gripper)
            except DatasetError as err:
                problems.append(str(err))
                entries[store] = None
                continue
            if entries[store] is None:
                record = entry_path(directory, shard, gripper).relative_to(directory)
                problems.append(f"{directory}: {store}: {span}: not finished for appended gripper {gripper!r} (no manifest record {record})")
            else:
                check_fingerprints(entries[store], span, store)
        for (store, name), array in reader._arrays.items():
            own = entries.get(store, entry)
            if own is None:
                continue  # an appended gripper's unfinished shard, reported above
            rel = shard_file(store, name, array.ndim, shard)
            where = f"{directory}: {store}/{name}: {span}"
            recorded = own["files"].get(rel)
            problem = shard_file_problem(directory, rel)  # missing or empty
            if problem is not None:
                problems.append(f"{where}: {problem}")
                continue
            with open(directory / rel, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()
            if recorded is None:
                problems.append(f"{where}: shard file {rel} is not in the manifest entry")
            elif digest != recorded:
                problems.append(f"{where}: shard file {rel} changed since it was written (sha256 mismatch)")
            try:
                block = np.asarray(array[scene_range.start : scene_range.stop])
            except Exception:  # noqa: BLE001 - find which scenes' chunks fail
                block = None
                for i in scene_range:
                    try:
                        array[i]
                    except Exception as err:  # noqa: BLE001
                        problems.append(f"{directory}: {store}/{name}: scene {i} (shard {shard}): unreadable chunk ({type(err).__name__}: {err})")
            if block is not None and (store, name) == (SCENES_STORE, "seed"):
                expected = np.arange(scene_range.start, scene_range.stop) + layout.base_seed
                if not np.array_equal(block, expected):
                    problems.append(f"{where}: seeds {block.tolist()} differ from base_seed + i")
    return problems


def _attribute_problems(directory: Path, layout: DatasetLayout, attributes: dict[str, dict[str, Any]]) -> list[str]:
    """One line per store whose recorded attributes differ from what ``dataset.json`` says they must be."""
    problems = []
    for store in store_arrays(layout):
        expected = _store_attributes(layout, store)
        found = {key: attributes.get(store, {}).get(key) for key in expected}
        differences = _differences(found, expected)
        if differences:
            text = "; ".join(d.replace("dataset has", "store has").replace("this run", "dataset.json") for d in differences)
            problems.append(f"{directory}: {store}: its recorded attributes disagree with dataset.json ({text})")
    return problems


def bytes_on_disk(directory: str | Path) -> dict[str, int]:
    """Bytes of the files of each store (relative path -> total)."""
    directory = Path(directory)
    layout = read_layout(directory)
    totals = {}
    for store in store_arrays(layout):
        totals[store] = sum(p.stat().st_size for p in (directory / store).rglob("*") if p.is_file())
    return totals
