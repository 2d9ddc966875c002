"""The timeline of a run record: one row per step, in words, for ``biggrasp replay``.

JSON topics are described by the renderer `EVENT_TEXT` holds for their topic; a topic without one (any new
JSON topic) is shown by name with its top-level fields, so new topics appear without code changes. A command
that adds a topic whose fields read badly that way adds one line to `EVENT_TEXT`. Consecutive messages of the
`FOLDED_TOPICS` (a pick attempt's joint states and poses, dozens per attempt) make one row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from biggrasp.record.replay import EventStep, ImageStep, LabelStep, MessageStep, Replay, SceneStep, Step

__all__ = ["EVENT_TEXT", "FOLDED_TOPICS", "TimelineRow", "describe", "fields_text", "timeline"]

MAX_FIELDS = 8
"""Fields shown per row for a topic without a renderer."""


@dataclass(frozen=True)
class TimelineRow:
    """One row of the timeline.

    Attributes
    ----------
    t_s : float or None
        Seconds since the run started (the ``/run/info`` log time); None when the record has no run info.
    topic : str
        The step's topic (``/camera`` for a scene step, ``/labels/<gripper>`` for a label step).
    kind : str
        ``scene``, ``labels``, ``event``, ``image`` or ``message``.
    text : str
        What happened, in words.
    data : dict
        JSON-ready detail: an event's payload; image shapes, dtypes and value ranges of scene and label steps.
    """

    t_s: float | None
    topic: str
    kind: str
    text: str
    data: dict[str, Any]

    def as_json(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "topic": self.topic, "kind": self.kind, "text": self.text, "data": self.data}


def _number(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    if not math.isfinite(value):
        return str(value)
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
        return f"{value:.3g}"
    return f"{value:.3f}".rstrip("0").rstrip(".") if abs(value) < 100 else f"{value:.1f}"


def _short(value: Any) -> str:
    if isinstance(value, dict):
        inner = [f"{k}={_short(v)}" for k, v in value.items() if not isinstance(v, (dict, list))]
        return "{" + ", ".join(inner[:4]) + (", ..." if len(inner) > 4 or len(inner) < len(value) else "") + "}"
    if isinstance(value, list):
        if len(value) <= 4 and all(not isinstance(v, (dict, list)) for v in value):
            return "[" + ", ".join(_number(v) for v in value) + "]"
        return f"[{len(value)} items]"
    if isinstance(value, str) and len(value) > 60:
        return value[:57] + "..."
    return _number(value)


def fields_text(data: Mapping[str, Any], skip: tuple[str, ...] = ()) -> str:
    """``key=value`` of the first `MAX_FIELDS` fields (nested values shortened), for any JSON payload."""
    items = [(k, v) for k, v in data.items() if k not in skip]
    text = " ".join(f"{k}={_short(v)}" for k, v in items[:MAX_FIELDS])
    return text + (f" (+{len(items) - MAX_FIELDS} fields)" if len(items) > MAX_FIELDS else "")


def _run_info(d: Mapping[str, Any]) -> str:
    versions = d.get("versions") or {}
    return (f"started: {d.get('command')} (seed {d.get('seed')}), biggrasp {versions.get('biggrasp')} on "
            f"{d.get('hostname')}, record format {d.get('format_version')}")


def _run_end(d: Mapping[str, Any]) -> str:
    took = f" after {_number(d.get('duration_s'))} s" if d.get("duration_s") is not None else ""
    return f"{d.get('status')}{took}" + (f": {d.get('error')}" if d.get("error") else "")


def _event(d: Mapping[str, Any]) -> str:
    return f"{d.get('message', '?')}" + (f": {fields_text(d, ('message',))}" if len(d) > 1 else "")


def _shard(d: Mapping[str, Any]) -> str:
    lo, hi = (d.get("scenes") or [None, None])[:2]
    stages = ", ".join(f"{k[:-2]} {_number(v)}" for k, v in d.items() if k.endswith("_s") and isinstance(v, (int, float)))
    labels = d.get("label_s") or {}
    label = ", ".join(f"{g} {_number(v)}" for g, v in labels.items()) if isinstance(labels, dict) else ""
    grasps = ", ".join(f"{g} {n}" for g, n in (d.get("grasps") or {}).items())
    return (f"shard {d.get('shard')}: scenes {lo}..{hi - 1 if isinstance(hi, int) else hi} in {_number(d.get('seconds'))} s "
            f"({stages}{'; label ' + label if label else ''}); grasps {grasps}")


def _generate_summary(d: Mapping[str, Any]) -> str:
    grasps = ", ".join(f"{g} {n}" for g, n in (d.get("grasps") or {}).items())
    return (f"{d.get('scenes')} scenes in {_number(d.get('seconds'))} s ({_number(d.get('scenes_per_s'))} scenes/s), "
            f"{_number((d.get('bytes_per_scene') or 0) / 1e3)} KB per scene; grasps {grasps}")


def _label_stats(d: Mapping[str, Any]) -> str:
    s = d.get("summary") or {}
    share = s.get("holding_share")
    held = f", {100 * share:.1f} % of object pixels hold" if isinstance(share, (int, float)) else ""
    return f"{d.get('gripper')}: {s.get('objects')} objects{held}, {s.get('objects_held')} objects held by some pixel"


def _scene_summary(d: Mapping[str, Any]) -> str:
    labels = ", ".join(f"{g} {_number(v)} s" for g, v in (d.get("label_s") or {}).items())
    return (f"{d.get('scene')}: {d.get('objects')} objects in {d.get('layers')} layers, {d.get('foreground_px')} object px; "
            f"scene {_number(d.get('scene_s'))} s, render {_number(1000 * (d.get('render_s') or 0))} ms, labels {labels}")


def _compare_report(d: Mapping[str, Any]) -> str:
    parts = []
    for gripper, row in (d.get("per_gripper") or {}).items():
        share = row.get("holding_share")
        parts.append(f"{gripper} holds {100 * share:.1f} % of {row.get('object_pixels')} px, {row.get('objects_held')}/{row.get('objects')} objects"
                     if isinstance(share, (int, float)) else gripper)
    failed = d.get("failed") or {}
    return "; ".join(parts) + (f"; ranking {' > '.join(d.get('ranking') or [])}" if d.get("ranking") else "") + (f"; failed {', '.join(failed)}" if failed else "")


def _grasp_result(d: Mapping[str, Any]) -> str:
    return (f"{d.get('gripper')} at {_short(d.get('at_m'))} m: target {d.get('target')}, force {_number(d.get('force_n'))} N "
            f"against weight {_number(d.get('weight_n'))} N, quality {_number(d.get('quality'))}, holds {d.get('holds')}")


def _pick_attempt(d: Mapping[str, Any]) -> str:
    rejected = d.get("rejected") or []
    return (f"{d.get('gripper')} / {d.get('planner')} round {d.get('round')} attempt {d.get('attempt')}: {d.get('reason')}"
            + (f" - {d.get('detail')}" if d.get("detail") else "")
            + (f" ({len(rejected)} grasp{'s' if len(rejected) != 1 else ''} turned down before it by the motion planner)" if rejected else ""))


def _pick_round(d: Mapping[str, Any]) -> str:
    return (f"{d.get('gripper')} / {d.get('planner')} round {d.get('round')} (seed {d.get('seed')}): {d.get('objects')} objects; "
            f"{d.get('successes')} successes, {d.get('removed')} removed, ended: {d.get('end')}")


def _pick_summary(d: Mapping[str, Any]) -> str:
    def pct(value: Any) -> str:
        return f"{100 * value:.1f} %" if isinstance(value, (int, float)) else "-"

    reasons = ", ".join(f"{n} {r}" for r, n in (d.get("reasons") or {}).items())
    return (f"{d.get('gripper')} / {d.get('planner')}: grasp success {pct(d.get('grasp_success_rate'))} of {d.get('attempts')} attempts, "
            f"declutter {pct(d.get('declutter_rate'))} of {d.get('objects')} objects" + (f"; {reasons}" if reasons else ""))


EVENT_TEXT: Mapping[str, Callable[[Mapping[str, Any]], str]] = MappingProxyType(
    {
        "/run/info": _run_info,
        "/run/end": _run_end,
        "/events": _event,
        "/generate/shard": _shard,
        "/generate/summary": _generate_summary,
        "/labels/stats": _label_stats,
        "/demo/scene_summary": _scene_summary,
        "/compare/report": _compare_report,
        "/grasp/result": _grasp_result,
        "/pick/attempt": _pick_attempt,
        "/pick/round": _pick_round,
        "/pick/summary": _pick_summary,
    }
)
"""Topic -> the words of one of its JSON messages. Topics not named here are shown by `fields_text`."""


def _image_info(array: np.ndarray) -> dict[str, Any]:
    info: dict[str, Any] = {"shape": list(array.shape), "dtype": str(array.dtype)}
    values = array
    if array.dtype.kind == "f":
        lo, hi = (float(array.min()), float(array.max())) if array.size else (0.0, 0.0)
        if not (np.isfinite(lo) and np.isfinite(hi)):  # NaN or inf somewhere: the range of the finite values
            values = array[np.isfinite(array)]
        elif array.size:
            info["min"], info["max"] = lo, hi
            return info
    if values.size:
        info["min"], info["max"] = float(values.min()), float(values.max())
    return info


def _scene_row(step: SceneStep) -> tuple[str, str, dict[str, Any]]:
    parts = []
    if step.document is not None:
        parts.append(f"scene: {len(step.document.get('objects') or [])} objects (seed {step.document.get('seed')})")
    elif step.objects:
        parts.append(f"scene: {len(step.objects)} object meshes")
    mask = step.images.get("mask")
    if step.width is not None:
        view = f"view {step.width} x {step.height} px"
        parts.append(view + (f", {int(mask.sum())} object px" if mask is not None else ""))
    if step.images:
        parts.append("images " + ", ".join(step.images))
    data = {
        "objects": len(step.document.get("objects") or []) if step.document is not None else len(step.objects),
        "seed": step.document.get("seed") if step.document is not None else None,
        "width": step.width,
        "height": step.height,
        "images": {name: _image_info(a) for name, a in step.images.items()},
    }
    return "/camera", "; ".join(parts) or "camera", data


def _label_row(step: LabelStep) -> tuple[str, str, dict[str, Any]]:
    labelled = int(step.mask.sum()) if step.mask is not None else None
    channels = {name: _image_info(a) for name, a in step.channels.items()}
    text = f"labels {step.gripper}: " + (f"{labelled} px labelled, " if labelled is not None else "") + f"{len(channels)} map channels"
    quality = step.channels.get("quality")
    if quality is not None and step.mask is not None and step.mask.any():
        q = quality[step.mask]
        text += f"; quality {_number(float(q.min()))}..{_number(float(q.max()))}"
    return f"/labels/{step.gripper}", text, {"gripper": step.gripper, "labelled_px": labelled, "channels": channels}


def describe(step: Step) -> tuple[str, str, str, dict[str, Any]]:
    """(topic, kind, text, data) of one step."""
    if isinstance(step, SceneStep):
        topic, text, data = _scene_row(step)
        return topic, "scene", text, data
    if isinstance(step, LabelStep):
        topic, text, data = _label_row(step)
        return topic, "labels", text, data
    if isinstance(step, EventStep):
        render = EVENT_TEXT.get(step.topic)
        text = render(step.data) if render is not None else fields_text(step.data)
        return step.topic, "event", text, step.data
    if isinstance(step, ImageStep):
        info = _image_info(step.image)
        return step.topic, "image", f"image {' x '.join(str(n) for n in step.image.shape[1::-1])} {info['dtype']}", info
    if isinstance(step, MessageStep):
        return step.topic, "message", step.schema_name, {"schema": step.schema_name}
    raise TypeError(f"not a replay step: {type(step).__name__}")


FOLDED_TOPICS = frozenset({"/pick/joint_states", "/pick/tf"})
"""Topics whose consecutive messages make one timeline row (`fold`)."""


def fold(steps: list[Step]) -> tuple[str, str, str, dict[str, Any]]:
    """(topic, kind, text, data) of consecutive steps of `FOLDED_TOPICS`: how many messages of each topic, the
    stages their joint states name and the time they span."""
    counts: dict[str, int] = {}
    stages: list[str] = []
    for step in steps:
        counts[step.topic] = counts.get(step.topic, 0) + 1
        if isinstance(step, EventStep):
            stage = step.data.get("stage")
            if isinstance(stage, str) and stage not in stages:
                stages.append(stage)
    span_s = (steps[-1].time_ns - steps[0].time_ns) / 1e9
    text = ", ".join(f"{n} {topic}" for topic, n in counts.items()) + f" over {_number(span_s)} s"
    if stages:
        text += f" (stages {', '.join(stages)})"
    return ", ".join(counts), "poses", text, {"messages": counts, "stages": stages, "span_s": span_s}


def timeline(replay: Replay) -> Iterator[TimelineRow]:
    """The rows of every step of the record, in order (a truncated record: as far as it goes); consecutive
    steps of `FOLDED_TOPICS` are one row of kind ``poses``."""
    start = replay.summary.start_ns

    def row(time_ns: int, topic: str, kind: str, text: str, data: dict[str, Any]) -> TimelineRow:
        return TimelineRow(t_s=(time_ns - start) / 1e9 if start is not None else None, topic=topic, kind=kind, text=text, data=data)

    folded: list[Step] = []
    for step in replay.steps():
        if isinstance(step, (EventStep, MessageStep)) and step.topic in FOLDED_TOPICS:
            folded.append(step)
            continue
        if folded:
            yield row(folded[0].time_ns, *fold(folded))
            folded = []
        yield row(step.time_ns, *describe(step))
    if folded:
        yield row(folded[0].time_ns, *fold(folded))
