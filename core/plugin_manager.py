"""The one plugin manager: loads the ``biggrasp.plugins`` entry points and validates every hook.

Bundled and third-party plugins take the same path: `load_registry` lists the entry points of every
installed distribution, imports each, registers it, refuses hook implementations that match no
specification, then collects what each hook returned into a `Registry`.
"""

from __future__ import annotations

import importlib.metadata as md
from collections.abc import Sequence
from typing import Any

import pluggy

from biggrasp import hookspecs
from biggrasp.errors import PluginError
from biggrasp.registry import GripperDefinition, PluginInfo, QualityMetricDefinition, Registry, freeze

# Collected in this order: a gripper's default metric is checked against the metrics already registered.
_HOOKS = {
    "object_sets": "biggrasp_object_sets",
    "scene_generators": "biggrasp_scene_generators",
    "quality_metrics": "biggrasp_quality_metrics",
    "grippers": "biggrasp_grippers",
}


class _PluginManager(pluggy.PluginManager):
    """Treats every ``biggrasp_*`` callable as a hook implementation, marked or not (as pytest does)."""

    def parse_hookimpl_opts(self, plugin: Any, name: str) -> Any:
        opts = super().parse_hookimpl_opts(plugin, name)
        if opts is None and name.startswith(hookspecs.HOOK_PREFIX) and callable(getattr(plugin, name, None)):
            opts = {}
        return opts


def build_plugin_manager(extra_plugins: Sequence[tuple[str, Any]] = ()) -> tuple[pluggy.PluginManager, list[PluginInfo]]:
    """Load and validate all plugins.

    Parameters
    ----------
    extra_plugins : (name, module-or-object) pairs registered after the entry points, for programs
        that embed biggrasp without installing a distribution; validated the same way.

    Returns
    -------
    The plugin manager and, per plugin, where it came from (without its registrations yet).
    """
    pm = _PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    infos: list[PluginInfo] = []
    seen: dict[str, str] = {}
    for ep in sorted(md.entry_points(group=hookspecs.ENTRY_POINT_GROUP), key=lambda e: e.name):
        dist = ep.dist.name if ep.dist is not None else "?"
        version = ep.dist.version if ep.dist is not None else "?"
        if ep.name in seen:
            raise PluginError(f"plugin name {ep.name!r} is registered by both {seen[ep.name]} and {dist}")
        seen[ep.name] = dist
        try:
            plugin = ep.load()
        except Exception as err:  # noqa: BLE001 - any import failure is reported with the plugin's name
            raise PluginError(f"plugin {ep.name!r} ({dist} {version}, {ep.value}) failed to load: {type(err).__name__}: {err}") from None
        _register(pm, ep.name, plugin)
        infos.append(PluginInfo(name=ep.name, distribution=dist, version=version, module=ep.value))
    for name, plugin in extra_plugins:
        if name in seen:
            raise PluginError(f"plugin name {name!r} is already registered by {seen[name]}")
        seen[name] = "<embedded>"
        _register(pm, name, plugin)
        infos.append(PluginInfo(name=name, distribution="<embedded>", version="", module=getattr(plugin, "__name__", repr(plugin))))
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as err:
        raise PluginError(f"plugin {err.plugin_name if hasattr(err, 'plugin_name') else '?'}: {err}; known hooks: {', '.join(_HOOKS.values())}") from None
    return pm, infos


def _register(pm: pluggy.PluginManager, name: str, plugin: Any) -> None:
    try:
        pm.register(plugin, name=name)
    except (pluggy.PluginValidationError, ValueError) as err:
        raise PluginError(f"plugin {name!r} is invalid: {err}") from None


def load_registry(extra_plugins: Sequence[tuple[str, Any]] = ()) -> Registry:
    """Build the `Registry` of everything the installed (and `extra_plugins`) plugins provide.

    Raises `PluginError` for a plugin that fails to import, an unknown hook, a hook that does not
    return a list of definitions, a name registered twice, or a gripper or quality metric whose definition
    does not satisfy the contract (`gripper_problems`, `metric_problems`).
    """
    pm, infos = build_plugin_manager(extra_plugins)
    tables: dict[str, dict[str, Any]] = {kind: {} for kind in _HOOKS}
    owners: dict[tuple[str, str], str] = {}
    provides: dict[str, dict[str, tuple[str, ...]]] = {info.name: {} for info in infos}
    for kind, hook_name in _HOOKS.items():
        for impl in getattr(pm.hook, hook_name).get_hookimpls():
            try:
                answer = impl.function()
            except Exception as err:  # noqa: BLE001
                raise PluginError(f"plugin {impl.plugin_name!r}: {hook_name}() raised {type(err).__name__}: {err}") from None
            if not isinstance(answer, (list, tuple)):
                raise PluginError(f"plugin {impl.plugin_name!r}: {hook_name}() must return a list, got {type(answer).__name__}")
            names = []
            for definition in answer:
                name = getattr(definition, "name", None)
                if not isinstance(name, str) or not name:
                    raise PluginError(f"plugin {impl.plugin_name!r}: {hook_name}() returned {definition!r} without a name")
                if name in tables[kind]:
                    raise PluginError(
                        f"{kind[:-1].replace('_', ' ')} {name!r} is registered by both "
                        f"{owners[(kind, name)]!r} and {impl.plugin_name!r}"
                    )
                problems = (gripper_problems(definition, tables["quality_metrics"]) if kind == "grippers"
                            else metric_problems(definition) if kind == "quality_metrics" else [])
                if problems:
                    raise PluginError(f"plugin {impl.plugin_name!r}: {kind[:-1].replace('_', ' ')} {name!r} does not satisfy the contract: {'; '.join(problems)}")
                tables[kind][name] = definition
                owners[(kind, name)] = impl.plugin_name
                names.append(name)
            if names:
                provides[impl.plugin_name][kind] = tuple(sorted(names))
    plugins = tuple(
        PluginInfo(info.name, info.distribution, info.version, info.module, freeze(provides[info.name])) for info in infos
    )
    return Registry(
        plugins=plugins,
        grippers=freeze(tables["grippers"]),
        object_sets=freeze(tables["object_sets"]),
        scene_generators=freeze(tables["scene_generators"]),
        quality_metrics=freeze(tables["quality_metrics"]),
    )


def metric_problems(definition: Any) -> list[str]:
    """What is wrong with a quality-metric definition ([] when it is sound)."""
    if not isinstance(definition, QualityMetricDefinition):
        return [f"expected a biggrasp.registry.QualityMetricDefinition, got {type(definition).__name__}"]
    return [] if callable(definition.compute) else ["compute is not callable"]


def gripper_problems(definition: Any, metrics: dict[str, QualityMetricDefinition]) -> list[str]:
    """What is wrong with a gripper definition ([] when it satisfies the contract).

    Checks the types of its parts, that its spec model builds with its defaults, that its map specs (for
    that spec) are `MapSpec`s with unique names including a one-channel ``quality`` within [0, 1], that its
    default metric is registered, that ``dataset_maps`` names declared maps, that a contact-model class has
    the protocol's methods, that an executor class has the `biggrasp.executor.Executor` methods with a
    ``grip(world, pose, depth_m)``, and that its network head (if any) fits its maps. An executor factory
    that is a function is checked on what it returns, when it is made (`biggrasp.sim.benchmark.make_executor`).
    """
    from pydantic import ValidationError

    from biggrasp.config import Config, format_validation_error
    from biggrasp.contact import CONTACT_MODEL_METHODS
    from biggrasp.executor import executor_class_problems
    from biggrasp.heads import NetworkHeadSpec
    from biggrasp.maps import map_table

    if not isinstance(definition, GripperDefinition):
        return [f"expected a biggrasp.registry.GripperDefinition, got {type(definition).__name__}"]
    problems = []
    if not (isinstance(definition.spec_model, type) and issubclass(definition.spec_model, Config)):
        return [f"spec_model must be a biggrasp.config.Config subclass, got {definition.spec_model!r}"]
    try:
        spec = definition.spec_model()
    except Exception as err:  # noqa: BLE001 - any failure of the plugin's own code is reported with its name
        return [f"spec_model() with its defaults fails: {type(err).__name__}: {err}"]
    if not callable(definition.contact_model):
        problems.append("contact_model is not callable")
    elif isinstance(definition.contact_model, type):
        missing = [m for m in CONTACT_MODEL_METHODS if not callable(getattr(definition.contact_model, m, None))]
        if missing:
            problems.append(f"contact_model class {definition.contact_model.__name__} has no {', '.join(m + '()' for m in missing)} (biggrasp.contact.ContactModel)")
    maps = {}
    if not callable(definition.map_specs):
        problems.append("map_specs is not callable")
    else:
        try:
            maps = map_table(definition.map_specs(spec))
        except ValidationError as err:
            problems.append(f"map_specs(spec) fails: {format_validation_error(err, err.title)}")
        except Exception as err:  # noqa: BLE001
            problems.append(f"map_specs(spec) fails: {type(err).__name__}: {err}")
        else:
            quality = maps.get("quality")
            if quality is None:
                problems.append("declares no 'quality' map")
            elif quality.channels != 1 or quality.bounds[0] < 0 or quality.bounds[1] > 1:
                problems.append(f"its 'quality' map must have 1 channel and bounds within [0, 1], has {quality.channels} and {quality.bounds}")
    if definition.default_metric not in metrics:
        problems.append(f"default_metric {definition.default_metric!r} is not a registered quality metric ({', '.join(sorted(metrics)) or 'none'})")
    elif metrics[definition.default_metric].needs_wrench and not definition.reports_wrench:
        problems.append(f"default_metric {definition.default_metric!r} needs wrench limits, and the gripper does not report them (reports_wrench)")
    if definition.dataset_maps is not None and maps:
        unknown = [m for m in definition.dataset_maps if m not in maps]
        if unknown or len(set(definition.dataset_maps)) != len(definition.dataset_maps):
            problems.append(f"dataset_maps {list(definition.dataset_maps)} must name declared maps once each" + (f" ({', '.join(unknown)} undeclared)" if unknown else ""))
    if definition.network_head is not None:
        try:
            head = definition.network_head(spec)
        except ValidationError as err:
            problems.append(f"network_head(spec) fails: {format_validation_error(err, err.title)}")
        except Exception as err:  # noqa: BLE001
            problems.append(f"network_head(spec) fails: {type(err).__name__}: {err}")
        else:
            if not isinstance(head, NetworkHeadSpec):
                problems.append(f"network_head(spec) must return a biggrasp.heads.NetworkHeadSpec, got {type(head).__name__}")
            elif maps:
                problems += [f"network head: {p}" for p in head.problems(maps)]
    if definition.executor is not None and not callable(definition.executor):
        problems.append("executor is not callable")
    elif isinstance(definition.executor, type):
        problems += [f"executor class {definition.executor.__name__}: {p} (biggrasp.executor.Executor)" for p in executor_class_problems(definition.executor)]
    return problems
