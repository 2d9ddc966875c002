"""Re-run a recorded ``scene``, ``render``, ``label`` or ``demo`` from its record alone and compare outputs.

Each recorded scene step is rebuilt from the record: the scene from its recorded ``/scene/document`` (for
``scene`` and ``demo`` the generator is also re-run from the recorded config and seed, and its document compared),
the view rendered again with the recorded camera, the noisy depth drawn again with the recorded noise seed, and
every recorded gripper's labels computed again with the recorded spec, metric and device. Every output is
compared with the recorded one bit for bit (NaN equal to NaN); on the same machine and package versions they
must all be identical. Records of ``pick`` and ``compare --pick`` are re-run attempt by attempt by
`biggrasp.record.resimulate_pick.resimulate_picks`, which `resimulate` hands them to.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biggrasp.errors import RecordError
from biggrasp.record.replay import EventStep, LabelStep, Replay, SceneStep, channel_names, objects_of_update

__all__ = ["Comparison", "StepCheck", "RESIMULATED_COMMANDS", "resimulate"]

RESIMULATED_COMMANDS = ("scene", "render", "label", "demo", "pick", "compare --pick")
"""Commands whose records `resimulate` re-runs."""


@dataclass(frozen=True)
class Comparison:
    """One recorded output against its re-computed value."""

    name: str
    identical: bool
    detail: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "identical": self.identical, "detail": self.detail}


@dataclass
class StepCheck:
    """The outputs of one recorded step, re-computed.

    Attributes
    ----------
    step : int
        Index of the step in `Replay.steps` (pick records: the check's number, one per round and attempt).
    what : str
        ``scene seed 3``, ``labels jaw (seed 3)`` or ``jaw / centroid round 0 (seed 3) attempt 1``.
    comparisons : list of Comparison
    """

    step: int
    what: str
    comparisons: list[Comparison] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return all(c.identical for c in self.comparisons)

    def as_json(self) -> dict[str, Any]:
        return {"step": self.step, "what": self.what, "identical": self.identical, "outputs": [c.as_json() for c in self.comparisons]}


def compare_arrays(name: str, recorded: np.ndarray, computed: np.ndarray) -> Comparison:
    """Bit-for-bit comparison of two arrays (NaN equals NaN), with how they differ when they do."""
    computed = np.asarray(computed)
    if recorded.shape != computed.shape:
        return Comparison(name, False, f"shape {computed.shape}, recorded {recorded.shape}")
    if recorded.dtype == bool or computed.dtype == bool:
        a, b = recorded.astype(bool), computed.astype(bool)
    else:
        a, b = recorded, computed.astype(recorded.dtype, copy=False)
    if a.dtype.kind == "f":
        same = (a == b) | (np.isnan(a) & np.isnan(b))
    else:
        same = a == b
    if same.all():
        return Comparison(name, True)
    differ = int((~same).sum())
    if a.dtype.kind == "f":
        gap = np.abs(a.astype(np.float64) - b.astype(np.float64))[~same]
        gap = gap[np.isfinite(gap)]
        largest = f", largest difference {gap.max():.3g}" if gap.size else ""
    else:
        largest = ""
    return Comparison(name, False, f"{differ} of {a.size} values differ{largest}")


def compare_json(name: str, recorded: Any, computed: Any) -> Comparison:
    if recorded == computed:
        return Comparison(name, True)
    if isinstance(recorded, dict) and isinstance(computed, dict):
        keys = sorted(k for k in set(recorded) | set(computed) if recorded.get(k) != computed.get(k))
        return Comparison(name, False, "differs in " + ", ".join(keys[:6]) + (" ..." if len(keys) > 6 else ""))
    return Comparison(name, False, "differs")


def _pipeline_config(config: Mapping[str, Any]):
    from biggrasp.pipeline import PipelineConfig

    fields = set(PipelineConfig.model_fields)
    return PipelineConfig.parse({k: v for k, v in config.items() if k in fields})


def _gripper_specs(summary, registry) -> dict[str, Any]:
    """gripper -> its spec as the run used it."""
    config = summary.config
    if summary.command == "label":
        named = {config["gripper"]: config["spec"]}
    else:
        named = dict(config.get("grippers") or {})
    specs = {}
    for name, data in named.items():
        if name in registry.grippers:
            specs[name] = registry.gripper(name).spec_model.parse(data)
    return specs


def resimulate(replay: Replay, registry=None) -> list[StepCheck]:
    """Re-compute every recorded scene step of `replay` and its label steps, and compare (a pick record: every
    recorded attempt, `biggrasp.record.resimulate_pick.resimulate_picks`).

    Raises
    ------
    RecordError
        The record is of another command, or does not hold what re-running needs (run info, documents).
    """
    from biggrasp.labelling import label_view, make_contact_model
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.render.camera import overhead_camera
    from biggrasp.render.camera import CameraConfig
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.scene.scene import resolve_scene

    summary = replay.summary
    from biggrasp.record.resimulate_pick import PICK_COMMANDS, resimulate_picks

    if summary.command in PICK_COMMANDS:
        return resimulate_picks(replay, registry)
    if summary.command not in RESIMULATED_COMMANDS:
        raise RecordError(
            f"{replay.path}: a {summary.command or 'record without run info'} record; --resimulate re-runs records of "
            f"{', '.join(RESIMULATED_COMMANDS)}"
        )
    registry = registry or load_registry()
    config = summary.config
    specs = _gripper_specs(summary, registry)
    device = config.get("device", "cpu")
    pipeline = ScenePipeline(_pipeline_config(config), registry) if summary.command in ("scene", "render", "demo") else None
    models: dict[str, Any] = {}
    checks: list[StepCheck] = []
    scene = view = None
    seed = None
    steps = list(replay.steps())
    for index, step in enumerate(steps):
        if isinstance(step, SceneStep):
            if step.document is None:
                raise RecordError(f"{replay.path}: scene step {index} holds no /scene/document to rebuild the scene from")
            document = step.scene_document()
            seed = document.seed
            check = StepCheck(index, f"scene seed {seed}")
            checks.append(check)
            if summary.command in ("scene", "demo"):
                regenerated = pipeline.scene(seed).document
                check.comparisons.append(compare_json("document from config and seed", step.document, regenerated.model_dump(mode="json")))
            scene = pipeline.resolve(document) if pipeline is not None else resolve_scene(document, registry)
            if step.objects:
                check.comparisons.extend(_compare_meshes(step, scene))
            if not step.images:
                view = None
                continue
            if summary.command == "label":
                camera = CameraConfig.model_validate(config["camera"])
                view = render_view(scene.geometry(MeshBank(device)), overhead_camera(camera, scene.table_size_m))
            else:
                view = pipeline.render(scene)
            computed = {"depth": view.depth, "mask": view.mask, "object_ids": view.object_ids}
            if "depth_noisy" in step.images:
                noise_seed = config.get("noise_seed") if summary.command == "render" else seed
                if noise_seed is None:
                    check.comparisons.append(Comparison("depth_noisy", False, "not re-computed: the record does not hold its noise seed"))
                else:
                    computed["depth_noisy"] = pipeline.noisy_depth(view, noise_seed)
            for name, recorded in step.images.items():
                if name in computed:
                    check.comparisons.append(compare_arrays(name, recorded, computed[name]))
        elif isinstance(step, LabelStep):
            if view is None or scene is None:
                raise RecordError(f"{replay.path}: label step {index} has no recorded view before it")
            spec = specs.get(step.gripper)
            check = StepCheck(index, f"labels {step.gripper} (seed {seed})")
            checks.append(check)
            if spec is None:
                check.comparisons.append(Comparison("labels", False, f"gripper {step.gripper!r} is not installed here"))
                continue
            definition = registry.gripper(step.gripper)
            if step.gripper not in models:
                models[step.gripper] = make_contact_model(definition, spec, device)
            metric = registry.metric_for(step.gripper, config["metric"]) if summary.command == "label" and config.get("metric") else None
            labels = label_view(definition, models[step.gripper], view, scene, metric)
            if step.mask is not None:
                check.comparisons.append(compare_arrays("mask", step.mask, labels.mask))
            computed = {}
            for name, spec_of_map in definition.maps(spec).items():
                array = np.asarray(labels.maps[name], dtype=np.float32)
                channels = array.reshape(-1, *array.shape[-2:])
                computed.update(zip(channel_names(name, spec_of_map), channels))
            for name, recorded in step.channels.items():
                check.comparisons.append(compare_arrays(name, recorded, computed[name]) if name in computed
                                         else Comparison(name, False, "the gripper no longer declares this map"))
            last_labels = labels
            stats = _recorded_stats(steps, index, step.gripper)
            if stats is not None and summary.command == "label":
                from biggrasp.label_stats import holds_image, object_label_stats, summarize

                rows = object_label_stats(last_labels, view.object_ids, {o.id: o.mass_kg for o in scene.document.objects}, holds_image(last_labels, view, scene))
                check.comparisons.append(compare_json("label statistics", stats, {"gripper": step.gripper, "summary": summarize(rows), "objects": rows}))
    if not checks:
        raise RecordError(f"{replay.path}: the record holds no scene step to re-run")
    return checks


def _recorded_stats(steps, index: int, gripper: str) -> dict[str, Any] | None:
    """The ``/labels/stats`` message of `gripper` that follows label step `index` (``label`` records)."""
    for step in steps[index + 1 :]:
        if isinstance(step, EventStep) and step.topic == "/labels/stats" and step.data.get("gripper") == gripper:
            return step.data
        if isinstance(step, (SceneStep, LabelStep)):
            return None
    return None


def _compare_meshes(step: SceneStep, scene) -> list[Comparison]:
    """The recorded object meshes and poses against those of the rebuilt scene (as `log_scene` writes them)."""
    from biggrasp.record.foxglove import MeshEntity, scene_update
    entities = [MeshEntity(id=f"object_{o.id}", vertices=m.vertices, faces=m.faces, pose=o.T) for o, m in zip(scene.document.objects, scene.models)]
    rebuilt = objects_of_update(scene_update(entities, frame_id="world", time_ns=step.time_ns))
    if [o.id for o in rebuilt] != [o.id for o in step.objects]:
        return [Comparison("meshes", False, f"objects {[o.id for o in rebuilt]}, recorded {[o.id for o in step.objects]}")]
    out = []
    for name, attribute in (("mesh vertices", "vertices"), ("mesh faces", "faces"), ("object poses", "pose")):
        recorded = np.concatenate([getattr(o, attribute).ravel() for o in step.objects]) if step.objects else np.zeros(0)
        computed = np.concatenate([getattr(o, attribute).ravel() for o in rebuilt]) if rebuilt else np.zeros(0)
        out.append(compare_arrays(name, recorded, computed))
    return out
