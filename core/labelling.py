"""Running a gripper plugin's contact model, checked against what it declared.

Every command labels through these functions: a plugin that raises, returns maps of the wrong shape or
dtype, NaN or infinity, values outside its declared bounds, or grasp results that do not match the
labelled pixels is reported as a `GripperError` naming the gripper and what was wrong, so a run over
several grippers can report it and go on with the others.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from biggrasp.config import Config
from biggrasp.contact import ContactModel, LabelMaps, contact_model_problems
from biggrasp.errors import BigGraspError, ConfigError, PluginError
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.maps import MapSpec, check_map
from biggrasp.quality import QualityContext
from biggrasp.registry import GripperDefinition, QualityMetricDefinition


class GripperError(PluginError):
    """A gripper plugin raised, or returned what its declarations do not allow; the message names the gripper."""


def _plugin_call(name: str, what: str, call, *args: Any) -> Any:
    """`call(*args)`; an exception of the plugin's own code becomes a GripperError naming it (a `BigGraspError`
    about the user's input keeps its type, prefixed with the gripper)."""
    try:
        return call(*args)
    except GripperError:
        raise
    except BigGraspError as err:
        raise type(err)(f"gripper {name!r}: {err}") from None
    except MemoryError:
        raise
    except Exception as err:  # noqa: BLE001 - whatever the plugin raises is reported with its name
        raise GripperError(f"gripper {name!r}: {what} raised {type(err).__name__}: {err}") from None


def make_contact_model(definition: GripperDefinition, spec: Config, device: str) -> ContactModel:
    """The gripper's contact model for `spec` on `device`, checked against the `ContactModel` protocol."""
    model = _plugin_call(definition.name, f"contact_model(spec, {device!r})", definition.contact_model, spec, device)
    problems = contact_model_problems(model)
    if problems:
        raise GripperError(f"gripper {definition.name!r}: its contact model {type(model).__name__} does not satisfy biggrasp.contact.ContactModel: {'; '.join(problems)}")
    return model


def check_results(name: str, results: object, count: int, what: str, wrench: bool | None = None) -> GraspResults:
    """`results` if they are `GraspResults` of `count` grasps with finite forces (and wrench limits exactly when
    `wrench` says so); GripperError otherwise."""
    if not isinstance(results, GraspResults):
        raise GripperError(f"gripper {name!r}: {what} returned {type(results).__name__}, expected biggrasp.grasps.GraspResults")
    if wrench is not None and wrench != (results.wrench is not None):
        raise GripperError(f"gripper {name!r}: {what} returned results {'without' if wrench else 'with'} wrench limits, "
                           f"but its definition says reports_wrench={wrench}")
    if len(results) != count:
        raise GripperError(f"gripper {name!r}: {what} returned results of {len(results)} grasps, expected {count}")
    if not np.isfinite(results.force_n).all():
        raise GripperError(f"gripper {name!r}: {what} returned {int((~np.isfinite(results.force_n)).sum())} NaN or infinite holding forces")
    return results


def check_labels(name: str, labels: object, maps: Mapping[str, MapSpec], view, wrench: bool | None = None) -> LabelMaps:
    """`labels` with their specs attached, if they are what the gripper declared over `view`.

    The mask must be the view's foreground; the maps exactly the declared ones, each passing `check_map`;
    the results those of the mask's pixels.
    """
    if not isinstance(labels, LabelMaps):
        raise GripperError(f"gripper {name!r}: label() returned {type(labels).__name__}, expected biggrasp.contact.LabelMaps")
    if labels.mask.shape != view.mask.shape or not np.array_equal(labels.mask, view.mask):
        raise GripperError(f"gripper {name!r}: label mask {labels.mask.shape} is not the view's foreground {view.mask.shape}")
    missing = [m for m in maps if m not in labels.maps]
    extra = [m for m in labels.maps if m not in maps]
    if missing or extra:
        raise GripperError(f"gripper {name!r}: label() returned maps {sorted(labels.maps)}; declared {sorted(maps)}"
                           + (f" (missing {', '.join(missing)})" if missing else "") + (f" (undeclared {', '.join(extra)})" if extra else ""))
    for map_name, spec in maps.items():
        problem = check_map(spec, labels.maps[map_name], labels.mask)
        if problem is not None:
            raise GripperError(f"gripper {name!r}: map {map_name!r} {problem}")
    if labels.results is None:
        raise GripperError(f"gripper {name!r}: label() returned no grasp results (LabelMaps.results)")
    check_results(name, labels.results, int(labels.mask.sum()), "label()", wrench)
    return LabelMaps(mask=labels.mask, maps=dict(labels.maps), units={m: s.unit for m, s in maps.items()}, specs=dict(maps),
                     results=labels.results, metric=labels.metric)


def label_view(definition: GripperDefinition, model: ContactModel, view, scene, metric: QualityMetricDefinition | None = None) -> LabelMaps:
    """The gripper's checked labels of `view`, with ``quality`` filled by `metric` (default: the gripper's own)."""
    labels = _plugin_call(definition.name, "label()", model.label, view, scene)
    labels = check_labels(definition.name, labels, definition.maps(model.spec), view, definition.reports_wrench)
    if metric is not None and metric.name != labels.metric:
        labels = apply_metric(definition.name, labels, metric, view, scene)
    return labels


def metric_values(gripper: str, results: GraspResults, metric: QualityMetricDefinition, context: QualityContext) -> np.ndarray:
    """`metric` of `results`: (G,) float32 in [0, 1], checked; ConfigError when the gripper lacks what it needs."""
    if metric.needs_wrench and results.wrench is None:
        raise ConfigError(f"quality metric {metric.name!r} needs wrench limits, which gripper {gripper!r} does not report; "
                          "metrics that need only forces: force_ratio, mass_centre, lift")
    try:
        values = metric.compute(results, context)
    except BigGraspError:
        raise
    except Exception as err:  # noqa: BLE001
        raise PluginError(f"quality metric {metric.name!r} on gripper {gripper!r} raised {type(err).__name__}: {err}") from None
    values = np.asarray(values)
    if values.shape != (len(results),) or values.dtype != np.float32:
        raise PluginError(f"quality metric {metric.name!r} returned {values.shape} {values.dtype}, expected ({len(results)},) float32")
    if not (np.isfinite(values).all() and (values >= 0).all() and (values <= 1).all()):
        raise PluginError(f"quality metric {metric.name!r} returned values outside [0, 1] or NaN for gripper {gripper!r}")
    return values


def apply_metric(gripper: str, labels: LabelMaps, metric: QualityMetricDefinition, view, scene) -> LabelMaps:
    """`labels` with ``quality`` recomputed by `metric` from their grasp results."""
    if labels.results is None:
        raise ConfigError(f"gripper {gripper!r}: these labels carry no grasp results; a quality metric cannot be applied")
    values = metric_values(gripper, labels.results, metric, QualityContext.for_labels(view, scene, labels.mask))
    quality = np.zeros(labels.mask.shape, dtype=np.float32)
    quality[labels.mask] = values
    return labels.replace({"quality": quality}, metric=metric.name)


def evaluate_poses(definition: GripperDefinition, model: ContactModel, scene, poses: GraspPoses) -> GraspResults:
    """The gripper's checked `evaluate` of `poses`."""
    results = _plugin_call(definition.name, "evaluate()", model.evaluate, scene, poses)
    return check_results(definition.name, results, len(poses), "evaluate()", definition.reports_wrench)


def grasp_at(definition: GripperDefinition, model: ContactModel, view, scene, xy: np.ndarray, approach: np.ndarray | None = None) -> GraspResults:
    """The gripper's checked `grasp_at`: one grasp above world `xy`."""
    results = _plugin_call(definition.name, "grasp_at()", model.grasp_at, view, scene, np.asarray(xy, dtype=np.float64), approach)
    return check_results(definition.name, results, 1, "grasp_at()", definition.reports_wrench)


def label_image(values: np.ndarray, mask: np.ndarray, dtype=np.float32) -> np.ndarray:
    """Per-grasp values (G, ...) in ``np.nonzero(mask)`` order scattered into an image (..., H, W); 0 outside."""
    values = np.asarray(values)
    h, w = mask.shape
    if values.ndim == 1:
        out = np.zeros((h, w), dtype=dtype)
        out[mask] = values
        return out
    out = np.zeros((values.shape[1], h, w), dtype=dtype)
    out[:, mask] = values.T
    return out
