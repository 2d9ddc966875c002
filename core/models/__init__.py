"""Trained networks shipped with biggrasp, one per gripper: ``<gripper>.safetensors`` with its checkpoint JSON
``<gripper>.json`` beside it (`biggrasp.network.checkpoint`), and its model card ``<gripper>.card.json``
(data, seeds, steps, metrics and the commands that rebuild it), written by ``biggrasp export-model``.

`default_checkpoint` is what ``plan`` and ``pick --planner bignet`` use when no checkpoint is given. The
folder searched is this package's, or ``$BIGGRASP_MODELS_DIR`` when set (a folder of the same layout).
This module imports nothing heavy.
"""

from __future__ import annotations

import os
from pathlib import Path

from biggrasp.errors import ConfigError

MODELS_DIR = Path(__file__).resolve().parent
MODELS_ENV = "BIGGRASP_MODELS_DIR"
CARD_SUFFIX = ".card.json"


def models_dir() -> Path:
    """The folder of shipped models: ``$BIGGRASP_MODELS_DIR`` when set, else this package's folder."""
    override = os.environ.get(MODELS_ENV)
    return Path(override) if override else MODELS_DIR


def shipped_models(folder: Path | None = None) -> dict[str, Path]:
    """gripper -> ``<gripper>.safetensors`` of every model in `folder` (default `models_dir()`) whose JSON is beside it."""
    folder = models_dir() if folder is None else Path(folder)
    if not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.safetensors")) if p.with_suffix(".json").is_file()}


def default_checkpoint(gripper: str, folder: Path | None = None) -> Path | None:
    """The shipped model of `gripper` (its .safetensors path), or None when none is shipped."""
    return shipped_models(folder).get(gripper)


def require_default_checkpoint(gripper: str | None, needs: str, folder: Path | None = None) -> Path:
    """`default_checkpoint(gripper)`, or ConfigError that starts with `needs` (what the command lacks, e.g.
    ``--planner network needs --checkpoint``) and says which models are shipped and where."""
    if gripper is None:
        raise ConfigError(f"{needs}, or the gripper whose shipped model to use")
    found = default_checkpoint(gripper, folder)
    if found is not None:
        return found
    models = shipped_models(folder)
    where = models_dir() if folder is None else Path(folder)
    have = f"shipped: {', '.join(models)}" if models else "none is shipped"
    raise ConfigError(f"{needs}: no trained model of gripper {gripper!r} in {where} ({have}; 'biggrasp export-model' ships one)")
