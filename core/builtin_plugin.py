"""The object sets, scene generator and quality metrics that ship with biggrasp, registered like any plugin."""

from __future__ import annotations

from biggrasp.registry import ObjectSetDefinition, QualityMetricDefinition, SceneGeneratorDefinition


def biggrasp_object_sets() -> list[ObjectSetDefinition]:
    from biggrasp.objects.sets import BuiltinObjectSet, MeshFolderObjectSet

    return [
        ObjectSetDefinition("builtin", BuiltinObjectSet, "procedural household shapes, no download"),
        ObjectSetDefinition("folder", MeshFolderObjectSet, "every OBJ/STL/PLY mesh (metres) in a folder"),
    ]


def biggrasp_scene_generators() -> list[SceneGeneratorDefinition]:
    from biggrasp.scene.clutter import GENERATOR_NAME, ClutterConfig, StackedClutterGenerator

    return [
        SceneGeneratorDefinition(
            GENERATOR_NAME, ClutterConfig, StackedClutterGenerator, "layers of objects in stable poses, dropped on each other"
        )
    ]


def biggrasp_quality_metrics() -> list[QualityMetricDefinition]:
    from biggrasp.quality import force_ratio, lift_quality, mass_centre_quality, wrench_resistance

    return [
        QualityMetricDefinition("force_ratio", force_ratio, description="BIG-Net eq. 17: exp(-(1 - F / max F)), F the holding force along the approach"),
        QualityMetricDefinition("mass_centre", mass_centre_quality, description="BIG-Net eq. 20: eq. 17 weighted by the grasp's distance from the target's mass centre in the image"),
        QualityMetricDefinition("lift", lift_quality, description="eq. 20 where the grasp holds its target (safety x its load), 0 elsewhere"),
        QualityMetricDefinition("wrench_resistance", wrench_resistance, needs_wrench=True,
                                description="Dex-Net 3.0: the contact's wrench set against the target's weight about its mass centre plus disturbances: max(0, 1 - 1/margin)"),
    ]
