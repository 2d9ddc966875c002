"""Training BIG-Net on a dataset's scenes: Adam on the head's masked losses, periodic validation, resumable
checkpoints, and a run record.

A run lives in one folder ``RUN``::

    RUN/train.json                     the TrainConfig, the training split's fingerprint and label means
    RUN/checkpoints/step-NNNNNNNNN.*   resumable checkpoints (weights, BatchNorm statistics, Adam's state)
    RUN/model.safetensors, model.json  the final network (no optimizer state)
    RUN/train-K.mcap                   the record of the K-th invocation (losses, validations, sample maps)

The batches of epoch e are a permutation fixed by ``(seed, e)`` and the depth noise of step k is drawn on the
training device for the whole global batch by a generator seeded with ``(seed, e, k)`` (``noise_draw =
"per_step"``; ``"per_scene"`` draws it with NumPy per ``(seed, e, scene)`` as the samples are read), so the
state after step k depends only on the config: a run killed at any moment and started again with the same
command resumes from its newest whole checkpoint and ends with the same weights as a run that was never
interrupted (on the same device and thread count). How the scenes are read (DataLoader processes, a cache,
or preloaded whole onto the device, `biggrasp.network.preload`) does not change the result.

A time limit stops a run after the step that crosses it, with a checkpoint, so that the same command started
again goes on from there (for machines that run one command for a bounded time).

On CUDA the step runs in bfloat16 autocast with channels-last tensors and cuDNN autotuning, `torch.compile`d
only when asked (on an H100 with torch 2.11 the compiled step's loss was NaN from the second step while the
same step uncompiled trained normally, so compiling is opt-in);
under ``torchrun`` (WORLD_SIZE > 1) each process trains on its share of every batch with
DistributedDataParallel and only rank 0 validates, writes checkpoints and the record. BatchNorm statistics are
taken over every process and each output's loss is divided by the global batch's pixels of its mask
(`biggrasp.network.distributed`), so that N processes take the step one process takes on the same global batch.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import Field

from biggrasp.config import Config
from biggrasp.errors import ConfigError, NetworkError
from biggrasp.files import check_apart, write_atomic
from biggrasp.heads import NetworkHeadSpec
from biggrasp.network.bignet import BigNet, BigNetConfig, bignet, count_parameters
from biggrasp.network.checkpoint import checkpoint_name, latest_checkpoint, load_training_state, read_description, save_checkpoint
from biggrasp.network.data import constant_prediction, dataset_head, epoch_batches, make_loader, to_device, training_means
from biggrasp.network.distributed import global_counts, global_mean
from biggrasp.network.losses import head_loss, loss_masks
from biggrasp.network.metrics import ErrorMeter, FlagMeter
from biggrasp.network.preload import PRELOAD_MODES, add_noise, step_noise
from biggrasp.seeds import MAX_SEED

RUN_FILE = "train.json"
RUN_FORMAT = "biggrasp.train/1"


class TrainConfig(Config):
    """Everything that decides a training run's result (the device and loader workers do not)."""

    data: str = Field(min_length=1, description="dataset directory")
    gripper: str = Field(min_length=1, description="the gripper whose labels are learnt")
    epochs: int = Field(10, ge=1, le=1_000_000)
    max_steps: int | None = Field(None, ge=1, le=10**10, description="stop after this many optimizer steps (default: all epochs)")
    batch: int = Field(80, ge=1, le=65536, description="scenes per step (paper: 80)")
    lr: float = Field(5e-4, gt=0.0, le=1.0, description="Adam learning rate (paper: 0.0005)")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="initial weights, batch order and depth noise")
    test_fraction: float = Field(0.1, gt=0.0, lt=1.0, description="share of scenes held out for validation (by scene hash)")
    split_seed: int = Field(0, ge=0, le=MAX_SEED)
    val_every: int | None = Field(None, ge=1, le=10**10, description="validate every this many steps (default: after each epoch)")
    val_scenes: int = Field(256, ge=1, le=10**7, description="held-out scenes per validation (the first ones)")
    checkpoint_every: int = Field(500, ge=1, le=10**10, description="steps between checkpoints (also after each epoch)")
    keep_checkpoints: int = Field(2, ge=1, le=1000)
    sample_images: int = Field(2, ge=0, le=64, description="held-out scenes whose predictions are recorded as images at each validation")
    noise_draw: Literal["per_step", "per_scene"] = Field(
        "per_step", description="per_step: the training depth noise of a step drawn on the training device, seeded by (seed, epoch, step), "
        "for any data path; per_scene: drawn with NumPy per (seed, epoch, scene) as each sample is read (DataLoader paths only)")
    network: BigNetConfig = Field(default_factory=BigNetConfig)


def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differences(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(f"{prefix}{key}: run has {x!r}, this command {y!r}")
    return out


def _fingerprint(scenes: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(scenes, dtype=np.int64).tobytes()).hexdigest()


def _resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        chosen = torch.device(device)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {device!r}: expected cpu, cuda, cuda:N or auto") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {device}: this torch has no CUDA device (torch {torch.__version__})")
    if chosen.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {device!r}: expected cpu, cuda, cuda:N or auto")
    return chosen


class _Distributed:
    """This process's place under torchrun (one process, rank 0, without it)."""

    def __init__(self, device: torch.device) -> None:
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.device = device
        if self.world > 1:
            import torch.distributed as dist

            if device.type == "cuda":
                self.device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
                torch.cuda.set_device(self.device)
            dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def positions(self, n: int) -> list[int]:
        """This rank's positions in a global batch of `n`; one (repeated) position each when the batch is
        smaller than the world."""
        if self.world == 1:
            return list(range(n))
        return list(range(self.rank, n, self.world)) if n >= self.world else [self.rank % n]

    def share(self, batch: list[int]) -> list[int]:
        """This rank's scenes of a global batch (`positions`)."""
        return [batch[p] for p in self.positions(len(batch))]

    def barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.destroy_process_group()


def validate(model: BigNet, loader, *, device: torch.device, amp: bool, channels_last: bool, units: dict[str, str],
             forward: Callable | None = None, samples: int = 0) -> tuple[dict[str, Any], list[dict[str, np.ndarray]]]:
    """Loss, eq. 25 errors and flag scores (`FlagMeter`) over `loader`'s scenes; and the first `samples`
    scenes' inputs, labels and predictions as arrays (for the record)."""
    forward = forward or model
    meter = ErrorMeter(model.head, units)
    flags = FlagMeter(model.head)
    parts_sum, part_pixels, pixels = {o.map: 0.0 for o in model.head.outputs}, {o.map: 0 for o in model.head.outputs}, 0
    kept: list[dict[str, np.ndarray]] = []
    was_training = model.training
    model.eval()
    with torch.no_grad():
        for batch in loader:
            batch = to_device(batch, device, channels_last=channels_last)
            with _autocast(device, amp):
                outputs, raw = forward(batch["depth"], with_raw=True)
            outputs = {k: v.float() for k, v in outputs.items()}
            _, parts = head_loss(model.head, outputs, {k: v.float() for k, v in raw.items()}, batch)
            counts = {where: int(m.sum()) for where, m in loss_masks(model.head, batch).items()}
            for o in model.head.outputs:  # each output's mean over its own mask's pixels of every batch
                parts_sum[o.map] += float(parts[o.map]) * counts[o.loss_where]
                part_pixels[o.map] += counts[o.loss_where]
            pixels += int(batch["mask"].sum())
            meter.add(outputs, batch)
            flags.add(outputs, batch)
            for i in range(min(samples - len(kept), len(batch["depth"]))):
                entry = {"scene": int(batch["scene"][i]), "depth": batch["depth"][i, 0].float().cpu().numpy(), "mask": batch["mask"][i].cpu().numpy()}
                for o in model.head.outputs:
                    entry[f"{o.map}/label"] = batch[o.map][i].float().cpu().numpy()
                    entry[f"{o.map}/pred"] = outputs[o.map][i].squeeze(0).cpu().numpy() if o.channels == 1 else outputs[o.map][i].cpu().numpy()
                kept.append(entry)
    model.train(was_training)
    losses = {k: v / max(part_pixels[k], 1) for k, v in parts_sum.items()}
    result = {"loss": sum(o.loss_weight * losses[o.map] for o in model.head.outputs), "losses": losses,
              "errors": meter.means(), "flags": flags.means(), "pixels": pixels}
    return result, kept


def baseline_errors(model: BigNet, loader, means: dict[str, list[float]], units: dict[str, str]) -> dict[str, float]:
    """Eq. 25 errors of predicting the training means everywhere (what learning must beat)."""
    meter = ErrorMeter(model.head, units)
    for batch in loader:
        meter.add(constant_prediction(model.head, means, batch["depth"]), batch)
    return meter.means()


def _autocast(device: torch.device, amp: bool):
    return torch.autocast(device_type="cuda", dtype=torch.bfloat16) if amp and device.type == "cuda" else contextlib.nullcontext()


def _log_samples(rec, step: int, samples: list[dict[str, np.ndarray]], time_ns: int, *, labels: bool) -> None:
    """Each sample's predicted maps (and, with `labels`, its depth and labels) as 32FC1 images, one per channel."""
    for k, entry in enumerate(samples):
        base = f"/train/samples/{k}"
        if labels:
            rec.log_depth(f"{base}/depth", entry["depth"].astype(np.float32), frame_id="camera", time_ns=time_ns)
            rec.log_mask(f"{base}/mask", entry["mask"], frame_id="camera", time_ns=time_ns)
        for key, array in entry.items():
            if "/" not in key or (key.endswith("/label") and not labels):
                continue
            name, kind = key.split("/")
            array = np.asarray(array, dtype=np.float32)
            planes = array.reshape(-1, *array.shape[-2:])
            for c, plane in enumerate(planes):
                suffix = "" if len(planes) == 1 else f"_{c}"
                rec.log_depth(f"{base}/{name}{suffix}_{kind}", np.ascontiguousarray(plane), frame_id="camera", time_ns=time_ns)


def _prune(folder: Path, keep: int) -> None:
    pairs = sorted(folder.glob("step-*.safetensors"))
    for old in pairs[:-keep]:
        for path in (old, old.with_suffix(".json")):
            path.unlink(missing_ok=True)


def _head_differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The settings in which two head JSONs of the same branches and outputs differ, by name
    (``angle.cos2phi.loss_where: run has None, this command 'quality'``)."""
    out = []
    for branch_a, branch_b in zip(a["branches"], b["branches"]):
        name = branch_a["name"]
        out += _differences({k: v for k, v in branch_a.items() if k != "outputs"}, {k: v for k, v in branch_b.items() if k != "outputs"}, f"{name}.")
        for output_a, output_b in zip(branch_a["outputs"], branch_b["outputs"]):
            out += _differences(output_a, output_b, f"{name}.{output_a['map']}.")
    return out + _differences(a.get("decoding", {}), b.get("decoding", {}), "decoding.")


def _check_resumed_head(checkpoint: Path, model: BigNet) -> None:
    """NetworkError unless `checkpoint` holds the head `model` has (the one the gripper's plugin now
    declares): a run begun with another head, e.g. before the chameleon's ``holds`` output existed, or with
    another loss (the jaw's angle and width before their loss was taken where a grasp exists only), cannot go
    on with this one: its remaining steps would not be those of the run its configuration describes. The
    stored head is read as this biggrasp reads it, so a field added since with a default that keeps the old
    behaviour does not count as a difference. (The backbone's numbers are part of the run's configuration,
    checked before.)"""
    stored = read_description(checkpoint).get("head")
    current = model.head.model_dump(mode="json")
    try:
        stored = NetworkHeadSpec.parse(stored).model_dump(mode="json")
    except (ConfigError, TypeError):
        pass  # compared as stored: it differs
    if stored == current:
        return

    def outputs(head: Any) -> str:
        try:
            return "; ".join(f"{b['name']}: {', '.join(o['map'] for o in b['outputs'])}" for b in head["branches"])
        except (KeyError, TypeError):
            return "unreadable"

    was, now = outputs(stored), outputs(current)
    if was != now:
        what = f"the run's head predicts ({was}), the gripper's head now ({now})"
    else:
        what = f"the gripper's head now declares other settings for the same outputs ({'; '.join(_head_differences(stored, current))})"
    raise NetworkError(f"{checkpoint}: {what}; the run cannot resume with this biggrasp: start a new run (another --out)")


def _next_record(out: Path) -> Path:
    k = 0
    while (out / f"train-{k}.mcap").exists():
        k += 1
    return out / f"train-{k}.mcap"


def _start_or_check_run(run_file: Path, out: Path, config: TrainConfig, train_set, val_set, fingerprint: str, maps: list[str],
                        steps_per_epoch: int, total_steps: int) -> dict[str, list[float]]:
    """Check `run_file` against this command (a resumed run) or write it (a new one); the training label means."""
    if run_file.is_file():
        stored = json.loads(run_file.read_text())
        if stored.get("format") != RUN_FORMAT:
            raise NetworkError(f"{run_file}: a run of format {stored.get('format')!r}; this biggrasp writes {RUN_FORMAT!r}")
        diffs = _differences({"noise_draw": "per_scene", **stored["config"]}, config.model_dump(mode="json"))
        if diffs:
            raise NetworkError(f"{out}: holds a run of another configuration ({'; '.join(diffs)}); resume it with the same options or choose another --out")
        if stored["train_fingerprint"] != fingerprint:
            raise NetworkError(f"{out}: the dataset's training scenes changed since this run started ({stored['train_scenes']} then, {len(train_set)} now); start a new run")
        return stored["train_means"]
    means = training_means(train_set, maps)
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"format": RUN_FORMAT, "config": config.model_dump(mode="json"), "train_scenes": len(train_set),
                       "test_scenes": len(val_set), "train_fingerprint": fingerprint, "train_means": means,
                       "steps_per_epoch": steps_per_epoch, "total_steps": total_steps}, indent=1)
    write_atomic(run_file, lambda tmp: tmp.write_text(text))
    return means


def train(
    config: TrainConfig,
    out: str | Path,
    *,
    device: str = "cpu",
    workers: int = 2,
    compile: bool = False,
    progress: bool = True,
    cache: bool = False,
    preload: str = "none",
    time_limit_s: float | None = None,
    registry=None,
    argv: list[str] | None = None,
    console=None,
) -> dict[str, Any]:
    """Train (or resume) the run in folder `out`; returns its summary (steps, last validation, timings).

    device : ``cpu``, ``cuda``, ``cuda:N`` or ``auto``. On CUDA: bfloat16 autocast and channels-last.
    compile : `torch.compile` the step (on any device; off by default, see the module docstring).
    workers : DataLoader processes reading the zarr stores (0: this process); with `preload`, the threads
        that read the shard files.
    cache : keep every scene in memory after its first read (small datasets; reads in this process). The
        samples, and so the result, are the same as without it.
    preload : ``none`` (read per sample), ``device`` (every training scene and the validation scenes read
        once, in bulk, into tensors on the training device; batches by indexing there) or ``host`` (the
        same tensors in this process's memory, batches copied to the device). The result is the same for
        all three (with ``noise_draw="per_step"``); a preload that does not fit is refused before reading.
    time_limit_s : stop after the step at which this many seconds have passed since the call began, with a
        checkpoint (and a validation); the summary then says ``stopped_early`` and the same call resumes.

    A run folder `out` that is the dataset folder, lies inside it or holds it is refused (ConfigError) before
    any work.
    """
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.record import Recorder

    t_start = time.perf_counter()
    out = Path(out)
    check_apart(out, "--out", config.data, "the dataset folder --data",
                "the run's checkpoints, model and records would mix with the dataset's files; name a run folder apart from the dataset")
    if preload not in PRELOAD_MODES:
        raise ConfigError(f"--preload {preload!r}: expected one of {', '.join(PRELOAD_MODES)}")
    if preload != "none" and cache:
        raise ConfigError("--cache and --preload are two ways of keeping the scenes in memory; choose one")
    if preload != "none" and config.noise_draw != "per_step":
        raise ConfigError(f"--preload {preload} draws the depth noise per step on the device; this run draws it {config.noise_draw.replace('_', ' ')}")
    if time_limit_s is not None and not time_limit_s > 0:
        raise ConfigError(f"--time-limit {time_limit_s}: expected a positive number of seconds")
    if registry is None:
        from biggrasp.plugin_manager import load_registry

        registry = load_registry()
    torch_device = _resolve_device(device)
    head, spec, units = dataset_head(config.data, config.gripper, registry)
    maps = [o.map for o in head.outputs]
    split = {"test_fraction": config.test_fraction, "split_seed": config.split_seed, "noise_seed": config.seed, "maps": maps}
    train_set = GraspDataset(config.data, config.gripper, split="train", **split)
    val_set = GraspDataset(config.data, config.gripper, split="test", **split)
    sigma_m = train_set.sigma_m
    per_step = config.noise_draw == "per_step"
    if per_step:  # the samples are read clean; the loop adds each step's noise on the device
        train_set = GraspDataset(config.data, config.gripper, split="train", **{**split, "noise_sigma_m": 0.0})
    if cache:  # the same samples, read once and kept in this process
        from biggrasp.network.data import CachedScenes

        clean = {**split, "noise_sigma_m": 0.0}
        train_set = CachedScenes(GraspDataset(config.data, config.gripper, split="train", **clean), sigma_m=0.0 if per_step else sigma_m, noise_seed=config.seed)
        val_set = CachedScenes(GraspDataset(config.data, config.gripper, split="test", **clean), sigma_m=val_set.sigma_m, noise_seed=config.seed)
        workers = 0
    steps_per_epoch = math.ceil(len(train_set) / config.batch)
    total_steps = config.epochs * steps_per_epoch if config.max_steps is None else min(config.max_steps, config.epochs * steps_per_epoch)

    dist = _Distributed(torch_device)
    torch_device = dist.device
    run_file = out / RUN_FILE
    fingerprint = _fingerprint(train_set.scene_indices)
    if dist.main:
        means = _start_or_check_run(run_file, out, config, train_set, val_set, fingerprint, maps, steps_per_epoch, total_steps)
    dist.barrier()  # rank 0 has written or checked train.json
    if not dist.main:
        means = json.loads(run_file.read_text())["train_means"]

    cuda = torch_device.type == "cuda"
    amp, channels_last = cuda, cuda
    n_val = min(config.val_scenes, len(val_set))
    val_batches = [list(range(i, min(i + config.batch, n_val))) for i in range(0, n_val, config.batch)]

    preloaded, preload_info = None, None
    if preload != "none":
        preloaded, preload_info = _preload(config, preload, torch_device, train_set, val_set, n_val, maps, sigma_m, workers)

    model = bignet(config.gripper, head=head, spec=spec, config=config.network, seed=config.seed).to(torch_device)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    if dist.world > 1:
        from biggrasp.network.distributed import distribute_batchnorm

        distribute_batchnorm(model)  # batch statistics over every process: the step of one process on the global batch
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    checkpoints = out / "checkpoints"
    step, resumed_from = 0, None
    latest = latest_checkpoint(checkpoints)
    history: list[dict[str, Any]] = []
    if latest is not None:
        _check_resumed_head(latest, model)
        state = load_training_state(latest, model, optimizer)
        step, resumed_from, history = int(state["step"]), str(latest), list(state.get("validations", []))
    forward: Callable = model
    if dist.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        forward = DistributedDataParallel(model, device_ids=[torch_device.index] if cuda else None)
    if compile:
        forward = torch.compile(forward)

    pin = cuda

    def val_loader():
        if preloaded is not None:
            return (preloaded["test"].batch(b, torch_device) for b in val_batches)
        return make_loader(val_set, val_batches, workers=workers, pin_memory=pin)

    def train_loader(batches: list[list[int]]):
        """This rank's share of each global batch, on the device, clean (per_step) or noisy (per_scene)."""
        if preloaded is not None:
            return (preloaded["train"].batch(dist.share(b), torch_device) for b in batches)
        return (to_device(b, torch_device) for b in make_loader(train_set, [dist.share(b) for b in batches], workers=workers, pin_memory=pin))

    summary: dict[str, Any] = {"out": str(out), "steps": total_steps, "resumed_from_step": step if resumed_from else None,
                               "parameters": count_parameters(model), "train_scenes": len(train_set), "test_scenes": len(val_set),
                               "preload": preload_info}
    if step >= total_steps and (out / "model.safetensors").is_file():
        summary.update(already_finished=True, validation=history[-1] if history else None)
        dist.close()
        return summary

    record = _next_record(out) if dist.main else None
    runtime = {"device": str(torch_device), "workers": workers, "cache": cache, "preload": preload_info, "time_limit_s": time_limit_s,
               "compile": compile, "bf16_autocast": amp, "channels_last": channels_last, "world_size": dist.world}
    rec_cm = Recorder(record, command="train", config={"train": config.model_dump(mode="json"), "runtime": runtime}, seed=config.seed, argv=argv) if dist.main else contextlib.nullcontext()
    with rec_cm as rec, cudnn_autotune(cuda):
        baseline = baseline_errors(model, val_loader(), means, units)
        summary["baseline_errors"] = baseline
        if rec is not None:
            rec.log_json("/train/info", {"parameters": summary["parameters"], "steps_per_epoch": steps_per_epoch, "total_steps": total_steps,
                                         "resumed_from": resumed_from, "start_step": step, "train_scenes": len(train_set), "test_scenes": len(val_set),
                                         "train_means": means, "baseline_errors": baseline, "runtime": runtime}, schema_name="biggrasp.TrainInfo")
        wait_s = compute_s = 0.0
        images = 0
        t_run = time.perf_counter()
        first_val = True
        stopped_early = False
        saved_at = None

        def run_validation(epoch: int) -> None:
            nonlocal first_val
            # the bare module: a DistributedDataParallel forward on rank 0 alone would wait for the others
            result, samples = validate(model, val_loader(), device=torch_device, amp=amp, channels_last=channels_last, units=units,
                                       samples=config.sample_images)
            entry = {"step": step, "epoch": epoch, **result}
            history.append(entry)
            if rec is not None:
                now = time.time_ns()
                rec.log_json("/train/validation", entry, time_ns=now, schema_name="biggrasp.Validation")
                _log_samples(rec, step, samples, now, labels=first_val)
            first_val = False

        def save(epoch: int) -> None:
            nonlocal saved_at
            saved_at = step
            if not dist.main:
                return
            training = {"step": step, "epoch": epoch, "steps_per_epoch": steps_per_epoch, "total_steps": total_steps,
                        "config": config.model_dump(mode="json"), "validations": history, "train_means": means, "baseline_errors": baseline}
            save_checkpoint(checkpoints / checkpoint_name(step), model, optimizer=optimizer, training=training)
            _prune(checkpoints, config.keep_checkpoints)

        def out_of_time() -> bool:
            """Whether the time limit has passed (under torchrun: on rank 0, so that every rank stops at one step)."""
            if time_limit_s is None:
                return False
            over = time.perf_counter() - t_start >= time_limit_s
            if dist.world > 1:
                import torch.distributed as tdist

                flag = torch.tensor([1.0 if over else 0.0], device=torch_device)
                tdist.broadcast(flag, src=0)
                over = bool(flag.item() > 0)
            return over

        bar = _progress(console, enabled=progress and dist.main)
        with bar:
            task = bar.add_task("train", total=total_steps, completed=step, loss=float("nan"), rate=0.0)
            model.train()
            while step < total_steps and not stopped_early:
                epoch = step // steps_per_epoch
                train_set.set_epoch(epoch)
                batches = epoch_batches(len(train_set), config.batch, seed=config.seed, epoch=epoch)[step % steps_per_epoch:]
                batches = batches[: total_steps - step]
                sizes = [len(b) for b in batches]  # scenes per step over all processes
                t_wait = time.perf_counter()
                for k, batch in enumerate(train_loader(batches)):
                    if per_step:
                        noise = step_noise((sizes[k], *batch["depth"].shape[1:]), sigma_m, seed=config.seed, epoch=epoch, step=step, device=torch_device)
                        batch["depth"] = add_noise(batch["depth"], noise[dist.positions(sizes[k])])
                    if channels_last:
                        batch["depth"] = batch["depth"].contiguous(memory_format=torch.channels_last)
                    t0 = time.perf_counter()
                    wait_s += t0 - t_wait
                    with _autocast(torch_device, amp):
                        outputs, raw = forward(batch["depth"], with_raw=True)
                    if dist.world > 1:  # every share divided by the global batch's pixels; DDP averages, so times the world
                        loss, parts = head_loss(head, outputs, raw, batch, counts=global_counts)
                        parts = {k: global_mean(v) * dist.world for k, v in parts.items()}
                        loss = loss * dist.world
                    else:
                        loss, parts = head_loss(head, outputs, raw, batch)
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    optimizer.step()
                    loss_value = float(global_mean(loss) if dist.world > 1 else loss.detach())  # waits for the step to finish
                    t_wait = time.perf_counter()
                    compute_s += t_wait - t0
                    step += 1
                    images += sizes[k]
                    rate = sizes[k] / max(t_wait - t0, 1e-9)
                    if not math.isfinite(loss_value):
                        raise NetworkError(f"training diverged at step {step}: the loss is {loss_value} (lower --lr?)")
                    if rec is not None:
                        rec.log_json("/train/step", {"step": step, "epoch": epoch, "loss": loss_value, "losses": {k: float(v.detach()) for k, v in parts.items()},
                                                     "lr": optimizer.param_groups[0]["lr"], "images_per_s": rate, "step_s": t_wait - t0},
                                     schema_name="biggrasp.TrainStep")
                    bar.update(task, advance=1, loss=loss_value, rate=images / max(compute_s + wait_s, 1e-9))
                    end_of_epoch = step % steps_per_epoch == 0 or step == total_steps
                    stopped_early = step < total_steps and out_of_time()
                    if (config.val_every is None and end_of_epoch) or (config.val_every is not None and step % config.val_every == 0) or step == total_steps \
                            or stopped_early:
                        if dist.main:
                            run_validation(epoch)
                    if step % config.checkpoint_every == 0 or end_of_epoch or stopped_early:
                        save(epoch)
                    if stopped_early:
                        break
                    t_wait = time.perf_counter()  # the checks and records above are not data waiting
        elapsed = time.perf_counter() - t_run
        if dist.main and not stopped_early:
            if not history or history[-1]["step"] != step:
                run_validation(max(step - 1, 0) // steps_per_epoch)
            final_training = {"step": step, "config": config.model_dump(mode="json"), "validations": history[-5:],
                              "train_means": means, "baseline_errors": baseline}
            save_checkpoint(out / "model", model, training=final_training)
        summary.update(validation=history[-1] if history else None, seconds=elapsed, images=images, stopped_early=stopped_early, step=step,
                       images_per_s=images / max(elapsed, 1e-9), data_wait_share=wait_s / max(wait_s + compute_s, 1e-9),
                       data_wait_s=wait_s, compute_s=compute_s, record=str(record) if record else None,
                       checkpoint=str(checkpoints / checkpoint_name(saved_at)) + ".safetensors" if stopped_early and saved_at is not None else None)
        if rec is not None:
            rec.log_json("/train/summary", summary, schema_name="biggrasp.TrainSummary")
    dist.close()
    return summary


@contextlib.contextmanager
def cudnn_autotune(enabled: bool):
    """cuDNN times its convolution algorithms for each new input shape and keeps the fastest (the training
    step's shapes are fixed, so this is paid once per shape); the process's previous setting is restored after.

    The algorithm chosen can differ between processes, so on CUDA a resumed run agrees with an uninterrupted one
    to rounding, not bit for bit (on the CPU nothing changes)."""
    previous = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = previous or enabled
    try:
        yield
    finally:
        torch.backends.cudnn.benchmark = previous


def _preload(config: TrainConfig, mode: str, device: torch.device, train_set, val_set, n_val: int, maps: list[str], sigma_m: float,
             threads: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The training scenes (clean) and the first `n_val` validation scenes (with their noise) as tensors where
    `mode` keeps them, after checking they fit; and what it took (scenes, bytes, seconds, scenes/s)."""
    from biggrasp.data.layout import read_layout
    from biggrasp.network.preload import check_memory, preload_splits, split_bytes, step_bytes, storage_device

    layout = read_layout(config.data)
    storage = storage_device(mode, device)
    scenes = len(train_set) + n_val
    data_bytes = split_bytes(layout, config.gripper, maps, scenes)
    width = config.network.encoder_channels[0] / BigNetConfig().encoder_channels[0]
    check_memory(mode, data_bytes=data_bytes, step_need=step_bytes(layout, config.batch, width), storage=storage, training=device, scenes=scenes)
    t0 = time.perf_counter()
    splits = {"train": train_set.scene_indices, "test": val_set.scene_indices[:n_val]}
    loaded = preload_splits(config.data, config.gripper, maps, splits, storage, noisy={"test": (val_set.sigma_m, config.seed)}, threads=max(threads, 1))
    if storage.type == "cuda":
        torch.cuda.synchronize(storage)
    seconds = time.perf_counter() - t0
    info = {"mode": mode, "storage": str(storage), "scenes": scenes, "bytes": data_bytes, "seconds": seconds, "scenes_per_s": scenes / max(seconds, 1e-9)}
    return loaded, info


def _progress(console, *, enabled: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]:.4g}"), TextColumn("{task.fields[rate]:.1f} img/s"),
        TimeElapsedColumn(), TimeRemainingColumn(),
        console=console, disable=not enabled, transient=False,
    )
