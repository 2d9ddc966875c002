"""Checkpoints: the weights as a safetensors file and, beside it, the JSON that built them. No pickle.

A checkpoint is a pair of files with one stem::

    NAME.safetensors   tensors: ``model.<state_dict key>`` (weights and BatchNorm statistics) and, for a
                       resumable training checkpoint, ``optimizer.<param index>.<key>`` (Adam's moments)
    NAME.json          {"format": "biggrasp.checkpoint/1", "gripper", "spec", "head", "network",
                        "training": {...}, "optimizer": {...}, "tensors_sha256", "biggrasp_version"}

The JSON is the single description of the network (gripper, its resolved spec, the head, the backbone's
numbers), so a checkpoint loads in a fresh process with no other file and gives identical outputs. The
JSON records the sha256 of its tensor file; a pair that does not match (a crash between the two writes)
is refused, and a training run resumes from the newest pair that does. Both files are written to a
temporary name, fsynced and renamed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from biggrasp import __version__
from biggrasp.errors import NetworkError
from biggrasp.files import file_sha256, write_atomic
from biggrasp.heads import NetworkHeadSpec
from biggrasp.network.bignet import BigNet, BigNetConfig

FORMAT = "biggrasp.checkpoint/1"
MODEL_PREFIX = "model."
OPTIMIZER_PREFIX = "optimizer."


def pair(path: str | Path) -> tuple[Path, Path]:
    """(NAME.safetensors, NAME.json) of a checkpoint named by either file."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".safetensors", ".json") else path
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def model_description(model: BigNet) -> dict[str, Any]:
    """The JSON that rebuilds `model`'s architecture: gripper, spec, head and backbone numbers."""
    return {
        "gripper": model.gripper,
        "spec": model.spec,
        "head": model.head.model_dump(mode="json"),
        "network": model.config.model_dump(mode="json"),
    }


def save_checkpoint(path: str | Path, model: BigNet, *, optimizer: torch.optim.Optimizer | None = None,
                    training: dict[str, Any] | None = None) -> Path:
    """Write the pair for `model` (and `optimizer`'s state, to resume); returns the .safetensors path."""
    from safetensors.torch import save_file

    tensors_path, json_path = pair(path)
    tensors_path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {MODEL_PREFIX + k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    optimizer_json = None
    if optimizer is not None:
        state = optimizer.state_dict()
        scalars: dict[str, dict[str, Any]] = {}
        for index, entry in state["state"].items():
            for key, value in entry.items():
                if isinstance(value, torch.Tensor):
                    tensors[f"{OPTIMIZER_PREFIX}{index}.{key}"] = value.detach().to("cpu").contiguous()
                else:
                    scalars.setdefault(str(index), {})[key] = value
        optimizer_json = {"type": type(optimizer).__name__, "param_groups": state["param_groups"], "scalars": scalars}
    write_atomic(tensors_path, lambda tmp: save_file(tensors, str(tmp), metadata={"format": FORMAT}))
    document = {
        "format": FORMAT,
        "biggrasp_version": __version__,
        **model_description(model),
        "training": training or {},
        "optimizer": optimizer_json,
        "tensors": tensors_path.name,
        "tensors_sha256": file_sha256(tensors_path),
    }
    text = json.dumps(document, indent=1, allow_nan=False)
    write_atomic(json_path, lambda tmp: tmp.write_text(text))
    return tensors_path


def read_description(path: str | Path, *, verify: bool = True) -> dict[str, Any]:
    """The checkpoint's JSON, checked: format version, and (with `verify`) the tensor file's sha256."""
    tensors_path, json_path = pair(path)
    if not json_path.is_file():
        raise NetworkError(f"{path}: no checkpoint here ({json_path.name} is missing; a checkpoint is NAME.safetensors with NAME.json beside it)")
    if not tensors_path.is_file():
        raise NetworkError(f"{path}: the checkpoint's tensors {tensors_path.name} are missing")
    try:
        document = json.loads(json_path.read_text())
    except (OSError, ValueError) as err:
        raise NetworkError(f"{json_path}: not a readable checkpoint description ({err})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        found = document.get("format") if isinstance(document, dict) else None
        raise NetworkError(f"{json_path}: checkpoint format {found!r}; this biggrasp reads {FORMAT!r}")
    if verify and file_sha256(tensors_path) != document.get("tensors_sha256"):
        raise NetworkError(f"{tensors_path}: its contents do not match {json_path.name} (an interrupted write, or files of two checkpoints)")
    return document


def build_from_description(document: dict[str, Any], where: str | Path = "checkpoint") -> BigNet:
    """An untrained `BigNet` of the architecture the checkpoint JSON describes."""
    from biggrasp.errors import ConfigError

    try:
        head = NetworkHeadSpec.parse(document["head"])
        config = BigNetConfig.parse(document["network"])
    except (KeyError, TypeError) as err:
        raise NetworkError(f"{where}: the checkpoint description lacks {err}") from None
    except ConfigError as err:
        raise NetworkError(f"{where}: the checkpoint's network does not validate ({err})") from None
    return BigNet(head, config, gripper=document.get("gripper"), spec=document.get("spec"))


def load_tensors(path: str | Path) -> dict[str, torch.Tensor]:
    """Every tensor of the checkpoint's safetensors file (CPU)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    tensors_path, _ = pair(path)
    try:
        return load_file(str(tensors_path), device="cpu")
    except (SafetensorError, OSError, ValueError) as err:
        raise NetworkError(f"{tensors_path}: not a readable safetensors file ({err})") from None


def _model_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k[len(MODEL_PREFIX):]: v for k, v in tensors.items() if k.startswith(MODEL_PREFIX)}


def load_model(path: str | Path) -> BigNet:
    """The network of a checkpoint, in eval mode on the CPU. `path`: NAME.safetensors, NAME.json, or a
    training run's folder (its final model, else its newest checkpoint)."""
    path = resolve_checkpoint(path)
    document = read_description(path)
    model = build_from_description(document, path)
    state = _model_state(load_tensors(path))
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise NetworkError(f"{path}: the weights do not fit the network its description builds ({str(err).splitlines()[0]})") from None
    return model.eval()


def load_training_state(path: str | Path, model: BigNet, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """Load weights and optimizer state of a training checkpoint into `model` and `optimizer` (in place);
    returns its ``training`` JSON."""
    document = read_description(path)
    tensors = load_tensors(path)
    model.load_state_dict(_model_state(tensors), strict=True)
    saved = document.get("optimizer")
    if saved is None:
        raise NetworkError(f"{path}: holds no optimizer state, so training cannot resume from it")
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith(OPTIMIZER_PREFIX):
            index, name = key[len(OPTIMIZER_PREFIX):].split(".", 1)
            state.setdefault(int(index), {})[name] = value
    for index, entries in saved.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(entries)
    optimizer.load_state_dict({"state": state, "param_groups": saved["param_groups"]})
    return document.get("training", {})


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint's .safetensors path from itself, its .json, or a run folder (``model`` first, else the
    newest sound pair in ``checkpoints/``)."""
    path = Path(path)
    if path.is_dir():
        final = path / "model.safetensors"
        if final.is_file():
            return final
        newest = latest_checkpoint(path / "checkpoints")
        if newest is None:
            raise NetworkError(f"{path}: no model.safetensors and no checkpoint in {path / 'checkpoints'}")
        return newest
    if not path.exists() and not pair(path)[0].exists():
        raise NetworkError(f"{path}: no such checkpoint")
    return pair(path)[0]


def checkpoint_name(step: int) -> str:
    return f"step-{step:09d}"


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The .safetensors of the newest sound pair ``step-NNNNNNNNN`` in `folder` (None when there is none)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    for candidate in sorted(folder.glob("step-*.safetensors"), reverse=True):
        try:
            read_description(candidate)
        except NetworkError:
            continue  # an interrupted pair: the one before it is whole
        return candidate
    return None
