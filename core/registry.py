"""What the plugins registered: grippers, quality metrics, object sets, scene generators, looked up by name."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from biggrasp.config import Config
from biggrasp.errors import PluginError

if TYPE_CHECKING:
    from biggrasp.contact import ContactModel
    from biggrasp.executor import Executor
    from biggrasp.heads import NetworkHeadSpec
    from biggrasp.maps import MapSpec
    from biggrasp.quality import QualityMetricFn


@dataclass(frozen=True)
class GripperDefinition:
    """A gripper as a plugin provides it (see `biggrasp.hookspecs.biggrasp_grippers`).

    Attributes
    ----------
    name : unique gripper name (``--gripper NAME``).
    spec_model : the `biggrasp.config.Config` subclass of its parameters; its defaults are the physical
        gripper (SI units in field names).
    contact_model : ``(spec, device) -> ContactModel``.
    map_specs : ``(spec) -> Sequence[MapSpec]``: every map ``label`` returns, declared.
    default_metric : the registered quality metric that fills its ``quality`` map.
    network_head : ``(spec) -> NetworkHeadSpec``, the head the shared backbone gets for this gripper, or None
        while it has none (training refuses the gripper by name).
    executor : ``(spec) -> Executor`` for the picking simulation, or None while it cannot be simulated.
    dataset_maps : the maps a dataset stores (None: every declared map); others must be derivable.
    reports_wrench : whether its `GraspResults` carry wrench limits (`GraspResults.wrench`), which metrics such
        as ``wrench_resistance`` need; checked on every result.
    description : one line for ``biggrasp plugins``.
    """

    name: str
    spec_model: type[Config]
    contact_model: Callable[[Config, str], ContactModel]
    map_specs: Callable[[Config], Sequence[MapSpec]]
    default_metric: str
    network_head: Callable[[Config], NetworkHeadSpec] | None = None
    executor: Callable[[Config], Executor] | None = None
    dataset_maps: tuple[str, ...] | None = None
    reports_wrench: bool = False
    description: str = ""

    def maps(self, spec: Config) -> dict[str, MapSpec]:
        """name -> MapSpec of every map `label` returns with `spec`."""
        from biggrasp.maps import map_table

        return map_table(self.map_specs(spec))

    def stored_maps(self, spec: Config) -> dict[str, MapSpec]:
        """The declared maps a dataset keeps (`dataset_maps`, in that order; all when None)."""
        maps = self.maps(spec)
        return maps if self.dataset_maps is None else {name: maps[name] for name in self.dataset_maps}


@dataclass(frozen=True)
class QualityMetricDefinition:
    """A quality metric (see `biggrasp.hookspecs.biggrasp_quality_metrics`).

    Attributes
    ----------
    name : unique metric name (``--metric NAME``).
    compute : ``(GraspResults, QualityContext) -> (G,) float32`` in [0, 1].
    needs_wrench : True when it reads `GraspResults.wrench` (grippers without wrench limits are refused).
    description : one line.
    """

    name: str
    compute: QualityMetricFn
    needs_wrench: bool = False
    description: str = ""


@dataclass(frozen=True)
class ObjectSetDefinition:
    """An object-set kind (see `biggrasp.hookspecs.biggrasp_object_sets`)."""

    name: str
    factory: Callable[..., Any]
    description: str = ""


@dataclass(frozen=True)
class SceneGeneratorDefinition:
    """A scene generator (see `biggrasp.hookspecs.biggrasp_scene_generators`)."""

    name: str
    config_model: type[Config]
    create: Callable[..., Any]
    description: str = ""


@dataclass(frozen=True)
class PluginInfo:
    """One loaded plugin: its entry-point name, distribution and what it registered."""

    name: str
    distribution: str
    version: str
    module: str
    provides: Mapping[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class Registry:
    """Read-only lookup of everything registered, built by `biggrasp.plugin_manager.load_registry`."""

    plugins: tuple[PluginInfo, ...]
    grippers: Mapping[str, GripperDefinition]
    object_sets: Mapping[str, ObjectSetDefinition]
    scene_generators: Mapping[str, SceneGeneratorDefinition]
    quality_metrics: Mapping[str, QualityMetricDefinition] = field(default_factory=dict)

    def gripper(self, name: str) -> GripperDefinition:
        return _lookup(self.grippers, name, "gripper")

    def object_set(self, name: str) -> ObjectSetDefinition:
        return _lookup(self.object_sets, name, "object set")

    def scene_generator(self, name: str) -> SceneGeneratorDefinition:
        return _lookup(self.scene_generators, name, "scene generator")

    def quality_metric(self, name: str) -> QualityMetricDefinition:
        return _lookup(self.quality_metrics, name, "quality metric")

    def metrics_for(self, gripper: str) -> dict[str, QualityMetricDefinition]:
        """The quality metrics that apply to `gripper` (those needing wrench limits only if it reports them)."""
        definition = self.gripper(gripper)
        return {n: m for n, m in self.quality_metrics.items() if definition.reports_wrench or not m.needs_wrench}

    def metric_for(self, gripper: str, metric: str | None) -> QualityMetricDefinition:
        """Metric `metric` (default: the gripper's own) if it applies to `gripper`; ConfigError otherwise."""
        from biggrasp.errors import ConfigError

        definition = self.gripper(gripper)
        chosen = self.quality_metric(metric if metric is not None else definition.default_metric)
        if chosen.needs_wrench and not definition.reports_wrench:
            usable = ", ".join(self.metrics_for(gripper))
            raise ConfigError(f"quality metric {chosen.name!r} needs wrench limits, which gripper {gripper!r} does not report; metrics for it: {usable}")
        return chosen

    def provider(self, gripper: str) -> PluginInfo:
        """The plugin that registers `gripper`."""
        self.gripper(gripper)
        return next(p for p in self.plugins if gripper in p.provides.get("grippers", ()))


def _lookup(table: Mapping[str, Any], name: str, what: str) -> Any:
    try:
        return table[name]
    except KeyError:
        known = ", ".join(sorted(table)) or "none"
        raise PluginError(f"unknown {what} {name!r}; registered: {known}") from None


def freeze(table: dict[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(sorted(table.items())))
