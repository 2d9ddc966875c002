"""Registers the parallel jaw through the same hook as any third-party plugin."""

from __future__ import annotations

from biggrasp.registry import GripperDefinition


def biggrasp_grippers() -> list[GripperDefinition]:
    from biggrasp.plugins.jaw.head import jaw_head
    from biggrasp.plugins.jaw.maps import jaw_map_specs
    from biggrasp.plugins.jaw.model import JawContactModel
    from biggrasp.plugins.jaw.spec import JawSpec

    return [
        GripperDefinition(
            executor=_executor,
            name="jaw",
            spec_model=JawSpec,
            contact_model=JawContactModel,
            map_specs=jaw_map_specs,
            default_metric="wrench_resistance",
            network_head=jaw_head,
            reports_wrench=True,
            description="parallel jaw, 85 mm opening, 18 yaws per pixel (antipodal, GG-CNN maps)",
            dataset_maps=("quality", "cos2phi", "sin2phi", "width", "holds"),
        )
    ]


def _executor(spec):
    """The picking simulation's executor (imported only when a pick needs it: it brings SAPIEN)."""
    from biggrasp.plugins.jaw.executor import jaw_executor

    return jaw_executor(spec)
