"""Every extension point of biggrasp, as pluggy hook specifications.

A plugin is a module (or object) exposed through the entry-point group ``biggrasp.plugins`` in its
distribution's metadata, for example in ``pyproject.toml``::

    [project.entry-points."biggrasp.plugins"]
    my_gripper = "my_package.plugin"

Every callable in it whose name starts with ``biggrasp_`` is a hook implementation (the
``@hookimpl`` marker is optional and only needed for options such as ``tryfirst``). A name that
matches no specification below is an error, so a misspelled hook cannot go unnoticed.

All hooks are called with no arguments and every plugin's answer is collected (none wins over
another). Names must be unique across all plugins; a second registration of a name is refused.
The bundled plugins (``biggrasp.builtin_plugin`` and the grippers in ``biggrasp.plugins``) are
discovered through the same entry points as third-party ones.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from biggrasp.registry import GripperDefinition, ObjectSetDefinition, QualityMetricDefinition, SceneGeneratorDefinition

PROJECT = "biggrasp"
HOOK_PREFIX = "biggrasp_"
ENTRY_POINT_GROUP = "biggrasp.plugins"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def biggrasp_grippers() -> list[GripperDefinition]:
    """Register grippers.

    Called once when the registry is built. Return a list (possibly empty) of
    `biggrasp.registry.GripperDefinition`, each bundling:

    - ``name``: unique gripper name used on the command line (``--gripper NAME``);
    - ``spec_model``: a `biggrasp.config.Config` subclass whose defaults are the physical gripper
      (SI units in field names), validated on construction; ``spec_model()`` must succeed;
    - ``contact_model``: ``(spec, device) -> ContactModel`` (`biggrasp.contact.ContactModel`: ``label(view,
      scene) -> LabelMaps``, ``evaluate(scene, poses) -> GraspResults``, ``grasp_at(view, scene, xy,
      approach) -> GraspResults``); what it returns is checked against the protocol when it is made;
    - ``map_specs``: ``(spec) -> list[MapSpec]``, every map ``label`` returns (`biggrasp.maps.MapSpec`:
      channels, dtype in memory and on disk, unit, bounds, precision, picture), including ``quality``
      with bounds within [0, 1];
    - ``default_metric``: the name of a registered quality metric (`biggrasp_quality_metrics`) that fills
      ``quality``;
    - ``network_head``: ``(spec) -> NetworkHeadSpec`` (`biggrasp.heads`): the outputs, activations, losses
      and grasp decoding of the gripper's head on the shared BIG-Net backbone, or None while it has none;
    - ``executor``: ``(spec) -> Executor`` (`biggrasp.executor.Executor`: ``tool``, ``grasp(results, i)``,
      ``prepare(world)``, ``grip(world, pose, depth_m)``, ``holding(world, grip)``, ``release(world, grip)``)
      that holds objects in the picking simulation, or None while the gripper cannot be simulated; an
      executor class is checked against the protocol when the registry is built, what a factory function
      returns when it is made; stages that need a missing part refuse the gripper by name;
    - ``dataset_maps``: the label maps a dataset stores (None: every declared map), so maps that can be
      derived from others cost no disk.

    The registry checks each definition when it is built (spec defaults, map specs, the head against the
    maps, the default metric, ``dataset_maps``) and refuses a plugin whose definition does not satisfy the
    contract, naming the plugin, the gripper and what is wrong.
    """


@hookspec
def biggrasp_quality_metrics() -> list[QualityMetricDefinition]:
    """Register quality metrics.

    Return a list of `biggrasp.registry.QualityMetricDefinition`: a unique ``name`` (``label --metric``,
    ``compare --metric``, a gripper's ``default_metric``), ``compute``: ``(GraspResults, QualityContext) ->
    (G,) float32`` in [0, 1] (`biggrasp.quality`: forces, seal, wrench limits, the target's mass and mass
    centre, the grasps' image positions), and ``needs_wrench`` when it reads `GraspResults.wrench`, so
    grippers without wrench limits are refused by name rather than given zeros.
    """


@hookspec
def biggrasp_object_sets() -> list[ObjectSetDefinition]:
    """Register object-set kinds.

    Return a list of `biggrasp.registry.ObjectSetDefinition`: a unique ``name`` (the value of
    ``ObjectSetConfig.kind`` and of ``ObjectSource.object_set`` in scene documents) and a
    ``factory``: ``(ObjectSetConfig) -> biggrasp.objects.ObjectSet``. The factory must raise
    `biggrasp.errors.ConfigError` for a configuration it cannot serve (say, a missing folder).
    """


@hookspec
def biggrasp_scene_generators() -> list[SceneGeneratorDefinition]:
    """Register scene generators.

    Return a list of `biggrasp.registry.SceneGeneratorDefinition`: a unique ``name``, the pydantic
    ``config_model`` of its settings, and ``create``: ``(config, bank) -> generator``, where ``bank``
    is a `biggrasp.render.MeshBank` the generator may ray-cast with and ``generator.generate(
    object_set, seed)`` returns a `biggrasp.scene.SceneDocument`. A generator may cache per-object
    work across calls; the same config, object set and seed must give the same document, bit for bit.
    """
