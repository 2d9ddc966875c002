"""Training data held whole on the training device: scenes read once, in bulk, then batches by indexing.

`GraspDataset` reads every stored array of a scene (its document, object ids, every label map) for each
sample, in DataLoader processes; at the paper's batch of 80 on a GPU that cannot keep up. With
``biggrasp train --preload device`` (or ``host``) the scenes of the run are instead read once, a whole shard
file per array at a time and only the arrays training uses (the depth, the gripper's label mask and the maps
its head predicts), into one tensor per array:

* ``depth`` : (n, 1, H, W) float32, metres (the stored dtype; float16 would change a 0.7 m depth by up to
  0.24 mm, so it is kept exact).
* ``mask`` : (n, H, W) bool.
* one tensor per map in its stored dtype (float16 maps stay float16: exact, converted to float32 per batch).
* ``scene`` : (n,) int64 scene indices.

A batch is then a gather of rows on the device. The training depth is stored clean and its Gaussian noise
is drawn per step on the training device (`step_noise`: a generator seeded by ``(seed, epoch, step)``, for
the whole global batch, so a resumed run, and a run split over several processes, sees the same noise). The
validation scenes are stored with their noise already added exactly as `GraspDataset` adds it, so
validation errors equal those of the DataLoader path and of ``biggrasp evaluate``.

`check_memory` refuses, before anything is read, a preload that does not fit: the bytes the scenes need
(`split_bytes`) plus an estimate of what the training step itself needs (`step_bytes`) against what the
device has free.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from biggrasp.data.layout import LABELS_DIR, SCENES_STORE, DatasetLayout, read_layout
from biggrasp.data.stores import shard_file, shard_file_problem
from biggrasp.errors import ConfigError, DatasetError

PRELOAD_MODES = ("none", "host", "device")
# Bytes per input pixel per image that one training step of the paper's network needs beyond the weights
# and Adam's state (the activations saved for the backward pass, the gradients of the maps): the peak RSS of
# a float32 step on the CPU at 240 x 240 grew by 386.7 MiB per image from batch 1 to 4 (7,040 B/px). bf16
# autocast on CUDA keeps smaller activations, so this bounds it from above.
STEP_BYTES_PER_PIXEL = 7_040
_TORCH_DTYPES = {"float16": torch.float16, "float32": torch.float32, "uint8": torch.uint8, "bool": torch.bool, "int32": torch.int32}


def _seed_int(*parts: int) -> int:
    """A 63-bit seed from a tuple of non-negative ints (a SeedSequence of them)."""
    return int(np.random.SeedSequence(tuple(int(p) for p in parts)).generate_state(1, dtype=np.uint64)[0]) >> 1


def step_noise(shape: tuple[int, ...], sigma_m: float, *, seed: int, epoch: int, step: int, device: torch.device) -> torch.Tensor:
    """Gaussian depth noise of one global batch, (B, 1, H, W) float32 metres on `device`, fixed by
    ``(seed, epoch, step)`` (torch's generator of that device type: CPU and CUDA draw different numbers)."""
    generator = torch.Generator(device=device)
    generator.manual_seed(_seed_int(seed, epoch, step))
    return torch.randn(shape, generator=generator, device=device, dtype=torch.float32) * float(sigma_m)


def add_noise(depth: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """`depth` + `noise` where depth > 0; pixels without a return (0) stay 0 (as `add_depth_noise`)."""
    return torch.where(depth > 0, depth + noise, torch.zeros((), dtype=depth.dtype, device=depth.device))


@dataclass
class PreloadedSplit:
    """The scenes of one split as tensors on one device (see the module docstring for the shapes).

    noisy : whether ``depth`` already holds its noise (validation) or is clean (training: `step_noise`).
    """

    depth: torch.Tensor
    mask: torch.Tensor
    maps: dict[str, torch.Tensor]
    scene: torch.Tensor
    noisy: bool

    def __len__(self) -> int:
        return int(self.scene.shape[0])

    @property
    def nbytes(self) -> int:
        tensors = [self.depth, self.mask, self.scene, *self.maps.values()]
        return sum(t.numel() * t.element_size() for t in tensors)

    def batch(self, rows: Sequence[int], device: torch.device, *, noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The samples at positions `rows` as a batch on `device`: the keys and dtypes of a DataLoader batch
        of `GraspDataset` (depth (B, 1, H, W) float32, mask bool, maps float32, scene int64). `noise`
        ((B, 1, H, W) on `device`) is added to a clean split's depth."""
        index = torch.as_tensor(list(rows), dtype=torch.int64, device=self.depth.device)
        out = {"depth": self.depth.index_select(0, index), "mask": self.mask.index_select(0, index)}
        for name, values in self.maps.items():
            out[name] = values.index_select(0, index)
        out["scene"] = self.scene.index_select(0, index)
        out = {k: v.to(device) for k, v in out.items()}
        for name in self.maps:
            out[name] = out[name].to(torch.float32)
        if noise is not None:
            if self.noisy:
                raise DatasetError("these scenes hold their noise already")
            out["depth"] = add_noise(out["depth"], noise)
        return out


def _map_dtypes(layout: DatasetLayout, gripper: str, maps: Sequence[str]) -> dict[str, tuple[str, tuple[int, ...]]]:
    entry = layout.grippers[gripper]
    return {name: (entry.maps[name].dtype, tuple(entry.maps[name].leading)) for name in maps}


def scene_bytes(layout: DatasetLayout, gripper: str, maps: Sequence[str]) -> int:
    """Bytes one preloaded scene takes: depth float32, mask bool, each map in its stored dtype, the index."""
    hw = layout.height * layout.width
    total = hw * (4 + 1) + 8
    for dtype, leading in _map_dtypes(layout, gripper, maps).values():
        total += hw * int(np.prod(leading or (1,))) * np.dtype(dtype).itemsize
    return total


def split_bytes(layout: DatasetLayout, gripper: str, maps: Sequence[str], scenes: int) -> int:
    """Bytes `scenes` preloaded scenes take (`scene_bytes` each)."""
    return scene_bytes(layout, gripper, maps) * int(scenes)


def step_bytes(layout: DatasetLayout, batch: int, width_scale: float = 1.0) -> int:
    """An upper estimate of the memory one training step of `batch` images needs beyond the data:
    ``STEP_BYTES_PER_PIXEL`` per pixel (the paper's widths; `width_scale` for a narrower backbone)."""
    return int(STEP_BYTES_PER_PIXEL * width_scale * batch * layout.height * layout.width)


def available_bytes(device: torch.device) -> int:
    """Memory free for new tensors on `device`: CUDA's free memory, or the host's MemAvailable (Linux; the
    free pages elsewhere)."""
    if device.type == "cuda":
        free, _total = torch.cuda.mem_get_info(device)
        return int(free)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def _gb(n: int) -> str:
    return f"{n / 1e9:.2f} GB ({n:,} bytes)"


def check_memory(mode: str, *, data_bytes: int, step_need: int, storage: torch.device, training: torch.device, scenes: int) -> None:
    """ConfigError when `data_bytes` of `scenes` preloaded scenes (plus `step_need` for the training step
    when they share the training device) exceed what `storage` has free; the message names both."""
    free = available_bytes(storage)
    needed = data_bytes + (step_need if storage == training or storage.type == training.type else 0)
    if needed > free:
        other = "--preload host (the scenes in RAM, batches copied to the device)" if mode == "device" else "--preload none (read per sample)"
        raise ConfigError(
            f"--preload {mode}: the {scenes:,} scenes need {_gb(data_bytes)} on {storage}"
            + (f", and training about {_gb(step_need)} more" if needed > data_bytes else "")
            + f", but {_gb(free)} are free there; use {other}, fewer --val-scenes, or a smaller dataset"
        )


def storage_device(mode: str, training: torch.device) -> torch.device:
    """Where `mode`'s scenes live: the training device (``device``) or the host (``host``)."""
    if mode == "device":
        return training
    if mode == "host":
        return torch.device("cpu")
    raise ConfigError(f"--preload {mode!r}: expected one of {', '.join(PRELOAD_MODES)}")


def _read_shard(arrays: dict[str, object], files: dict[str, tuple[str, str]], start: int, stop: int, root: Path, shard: int) -> dict[str, np.ndarray]:
    """The scenes `start`..`stop - 1` of every array; `files` names each array's (store, array) in the dataset."""
    out = {}
    for name, array in arrays.items():
        store, array_name = files[name]
        problem = shard_file_problem(root, shard_file(store, array_name, array.ndim, shard))
        if problem is not None:  # zarr would read the shard as unwritten: zeros
            raise DatasetError(f"{root}: {store}/{array_name}: shard {shard} (scenes {start}..{stop - 1}): {problem}")
        try:
            out[name] = np.asarray(array[start:stop])
        except Exception as err:  # noqa: BLE001 - a CRC32C mismatch is a ValueError, a truncated file others
            raise DatasetError(f"{root}: {name}: shard {shard} (scenes {start}..{stop - 1}) cannot be read ({type(err).__name__}: {err})") from None
    return out


def preload_splits(
    root: str | Path,
    gripper: str,
    maps: Sequence[str],
    splits: dict[str, np.ndarray],
    device: torch.device,
    *,
    noisy: dict[str, tuple[float, int]] | None = None,
    threads: int | None = None,
) -> dict[str, PreloadedSplit]:
    """Read the scenes `splits` name (split -> sorted scene indices of finished shards) into tensors on
    `device`, one read of each needed array per shard file (a shard serves every split).

    noisy : split -> (sigma_m, noise_seed) for the splits stored with their noise, added per scene exactly as
        `GraspDataset` (epoch 0) adds it; the other splits are stored clean.
    threads : reader threads (zstd decoding releases the GIL); default min(8, cores).

    Returns split -> `PreloadedSplit`, rows in the order of its indices. DatasetError names the shard of a
    file that cannot be read.
    """
    import zarr

    from biggrasp.data.torch_dataset import noise_seed_of
    from biggrasp.render.noise import add_depth_noise

    root = Path(root)
    layout = read_layout(root)
    noisy = noisy or {}
    hw = (layout.height, layout.width)
    dtypes = _map_dtypes(layout, gripper, maps)
    labels = f"{LABELS_DIR}/{gripper}.zarr"
    files = {"depth": (SCENES_STORE, "depth"), "mask": (labels, "mask"), **{f"map:{name}": (labels, name) for name in maps}}
    try:
        sources = {key: zarr.open_array(str(root / store / name), mode="r", zarr_format=3) for key, (store, name) in files.items()}
    except Exception as err:  # noqa: BLE001 - zarr raises many types; all mean an unreadable store
        raise DatasetError(f"{root}: the stores cannot be opened for preloading ({type(err).__name__}: {err})") from None
    out: dict[str, PreloadedSplit] = {}
    for split, scenes in splits.items():
        n = len(scenes)
        out[split] = PreloadedSplit(
            depth=torch.empty((n, 1, *hw), dtype=torch.float32, device=device),
            mask=torch.empty((n, *hw), dtype=torch.bool, device=device),
            maps={name: torch.empty((n, *leading, *hw), dtype=_TORCH_DTYPES[dtype], device=device) for name, (dtype, leading) in dtypes.items()},
            scene=torch.as_tensor(np.asarray(scenes, dtype=np.int64)).to(device),
            noisy=split in noisy,
        )
    # (shard) -> [(split, positions in the split, rows in the shard)]
    work: dict[int, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    for split, scenes in splits.items():
        scenes = np.asarray(scenes, dtype=np.int64)
        shards = scenes // layout.scenes_per_shard
        for shard in np.unique(shards):
            positions = np.flatnonzero(shards == shard)
            work.setdefault(int(shard), []).append((split, positions, scenes[positions] - int(shard) * layout.scenes_per_shard))

    def read(shard: int) -> tuple[int, dict[str, np.ndarray]]:
        r = layout.shard_range(shard)
        return shard, _read_shard(sources, files, r.start, r.stop, root, shard)

    threads = threads or min(8, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        for shard, values in pool.map(read, sorted(work)):
            start = layout.shard_range(shard).start
            for split, positions, rows in work[shard]:
                dest = out[split]
                where = torch.as_tensor(positions, dtype=torch.int64, device=device)
                depth = values["depth"][rows]
                if split in noisy:
                    sigma, seed = noisy[split]
                    depth = np.stack([add_depth_noise(d, sigma, noise_seed_of(seed, 0, start + int(k))) for d, k in zip(depth, rows)])
                dest.depth.index_copy_(0, where, torch.from_numpy(np.ascontiguousarray(depth[:, None])).to(device))
                dest.mask.index_copy_(0, where, torch.from_numpy(np.ascontiguousarray(values["mask"][rows], dtype=bool)).to(device))
                for name in maps:
                    dest.maps[name].index_copy_(0, where, torch.from_numpy(np.ascontiguousarray(values[f"map:{name}"][rows])).to(device))
    return out
