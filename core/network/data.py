"""What training and evaluation read from a dataset: the gripper's head for the dataset's spec, batches in a
seeded order, and a DataLoader over `biggrasp.data.torch_dataset.GraspDataset`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from biggrasp.data.layout import read_layout
from biggrasp.errors import BigGraspError, DatasetError, NetworkError
from biggrasp.heads import NetworkHeadSpec


def dataset_head(root: str | Path, gripper: str, registry) -> tuple[NetworkHeadSpec, dict[str, Any], dict[str, str]]:
    """(head, spec JSON, {map: unit}) of `gripper` as the dataset at `root` was labelled: the head the plugin
    declares for the spec stored in the dataset, checked against the maps the dataset holds."""
    layout = read_layout(root)
    if gripper not in layout.grippers:
        raise DatasetError(f"{root}: no gripper {gripper!r} in this dataset; it has {', '.join(sorted(layout.grippers))}")
    entry = layout.grippers[gripper]
    definition = registry.gripper(gripper)
    if definition.network_head is None:
        raise NetworkError(f"gripper {gripper!r} declares no network head, so it cannot be trained")
    spec = definition.spec_model.parse(entry.spec)
    head = definition.network_head(spec)
    missing = [o.map for o in head.outputs if o.map not in entry.maps]
    if missing:
        raise DatasetError(f"{root}: the {gripper!r} labels lack map {', '.join(map(repr, missing))} that its network head predicts "
                           f"(a dataset labelled before the head predicted it, or one that chose its maps): generate it again with this biggrasp")
    for o in head.outputs:
        channels = int(np.prod(entry.maps[o.map].leading)) if entry.maps[o.map].leading else 1
        if channels != o.channels:
            raise DatasetError(f"{root}: map {o.map!r} has {channels} channel(s) in the dataset, the head predicts {o.channels}")
    return head, spec.model_dump(mode="json"), {name: schema.unit for name, schema in entry.maps.items()}


def epoch_batches(n: int, batch: int, *, seed: int, epoch: int, shuffle: bool = True) -> list[list[int]]:
    """Indices 0..n-1 in batches of `batch` (the last may be smaller): a permutation fixed by (seed, epoch),
    so a resumed run sees the same batches in the same order."""
    order = np.random.default_rng((seed, epoch)).permutation(n) if shuffle else np.arange(n)
    return [order[i:i + batch].tolist() for i in range(0, n, batch)]


class WorkerErrors:
    """Iterates a DataLoader; a `BigGraspError` a worker process raised comes out as it was raised there.

    torch re-raises a worker's exception as the same type with a new message: "Caught DatasetError in
    DataLoader worker process 0. Original Traceback ..." and the whole traceback, which the CLI would print
    as its one error line. The original message is the traceback's last line, after the class name.
    """

    def __init__(self, loader: DataLoader) -> None:
        self.loader = loader

    def __len__(self) -> int:
        return len(self.loader)

    def __iter__(self) -> Iterator[Any]:
        batches = iter(self.loader)
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except BigGraspError as err:
                raise type(err)(worker_message(err)) from None
            yield batch


def worker_message(err: BaseException) -> str:
    """The message `err` had in the DataLoader worker that raised it (its own message if it was not re-raised)."""
    text = str(err)
    if not text.startswith("Caught ") or "Original Traceback" not in text:
        return text
    last = next((line for line in reversed(text.splitlines()) if line.strip()), text)
    for name in (f"{type(err).__module__}.{type(err).__qualname__}: ", f"{type(err).__qualname__}: "):
        if last.startswith(name):
            return last[len(name):]
    return last


def make_loader(dataset, batches: Sequence[Sequence[int]], *, workers: int, pin_memory: bool = False) -> WorkerErrors:
    """A DataLoader yielding `batches` of `dataset` in order, read by `workers` processes (0: this one); a
    worker's `BigGraspError` is raised with its own message (`WorkerErrors`)."""
    return WorkerErrors(DataLoader(
        dataset,
        batch_sampler=[list(b) for b in batches],
        num_workers=workers,
        pin_memory=pin_memory,
        prefetch_factor=4 if workers > 0 else None,
    ))


def to_device(batch: dict[str, torch.Tensor], device: torch.device, *, channels_last: bool = False) -> dict[str, torch.Tensor]:
    """The batch's tensors on `device` (non-blocking from pinned memory); depth channels-last if asked."""
    moved = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    if channels_last:
        moved["depth"] = moved["depth"].contiguous(memory_format=torch.channels_last)
    return moved


def training_means(dataset, maps: Sequence[str], *, scenes: int = 64) -> dict[str, list[float]]:
    """Per map, the mean label over the foreground pixels of the first `scenes` scenes (per channel; unit
    vectors renormalised): the constant prediction a network must beat."""
    sums: dict[str, np.ndarray] = {}
    count = 0
    for k in range(min(scenes, len(dataset))):
        sample = dataset[k]
        mask = sample["mask"].numpy()
        count += int(mask.sum())
        for name in maps:
            values = sample[name].numpy()
            values = values[None] if values.ndim == 2 else values
            sums[name] = sums.get(name, 0.0) + values[:, mask].sum(axis=1, dtype=np.float64)
    if count == 0:
        raise DatasetError(f"{dataset.root}: the first {scenes} training scenes have no labelled pixel")
    return {name: (s / count).tolist() for name, s in sums.items()}


def constant_prediction(head: NetworkHeadSpec, means: dict[str, list[float]], like: torch.Tensor) -> dict[str, torch.Tensor]:
    """{map: (N, C, H, W)} filled with the training means (unit vectors normalised), shaped like `like`'s depth."""
    n, _, h, w = like.shape
    out = {}
    for o in head.outputs:
        value = torch.tensor(means[o.map], dtype=torch.float32)
        if o.activation == "l2_normalize":
            value = value / value.norm().clamp_min(1e-12) * o.scale
        out[o.map] = value.view(1, -1, 1, 1).expand(n, o.channels, h, w)
    return out


class CachedScenes(torch.utils.data.Dataset):
    """A `GraspDataset`'s samples kept in memory after their first read, for datasets that fit in RAM.

    `clean` must read without noise (``noise_sigma_m=0``); the depth noise is added to each sample as
    `GraspDataset` adds it (σ `sigma_m`, seeded by ``(noise_seed, epoch, scene)``), so a sample is the same
    as the uncached dataset's in every epoch. Read it in one process (DataLoader ``num_workers=0``): a
    worker process would fill a cache of its own and drop it.
    """

    def __init__(self, clean, *, sigma_m: float, noise_seed: int, epoch: int = 0) -> None:
        if clean.sigma_m != 0.0:
            raise NetworkError(f"CachedScenes needs a dataset read without noise, this one adds sigma {clean.sigma_m} m")
        self.clean = clean
        self.sigma_m = float(sigma_m)
        self.noise_seed = int(noise_seed)
        self.epoch = int(epoch)
        self.scene_indices = clean.scene_indices
        self.root = clean.root
        self._samples: dict[int, dict[str, torch.Tensor]] = {}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.clean)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        from biggrasp.data.torch_dataset import noise_seed_of
        from biggrasp.render.noise import add_depth_noise

        if k not in self._samples:
            self._samples[k] = self.clean[k]
        sample = dict(self._samples[k])
        scene = int(sample["scene"])
        depth = add_depth_noise(sample["depth"][0].numpy(), self.sigma_m, noise_seed_of(self.noise_seed, self.epoch, scene))
        sample["depth"] = torch.from_numpy(depth).unsqueeze(0)
        return sample
