"""Registers the suction cup through the same hook as any third-party plugin."""

from __future__ import annotations

from biggrasp.registry import GripperDefinition


def biggrasp_grippers() -> list[GripperDefinition]:
    from biggrasp.plugins.suction.head import suction_head
    from biggrasp.plugins.suction.maps import suction_map_specs
    from biggrasp.plugins.suction.model import SuctionContactModel
    from biggrasp.plugins.suction.spec import SuctionSpec

    return [
        GripperDefinition(
            executor=_executor,
            name="suction",
            spec_model=SuctionSpec,
            contact_model=SuctionContactModel,
            map_specs=suction_map_specs,
            default_metric="wrench_resistance",
            network_head=suction_head,
            reports_wrench=True,
            description="compliant vacuum cup, 15 mm lip (Dex-Net 3.0 seal and wrench resistance)",
            dataset_maps=("approach", "quality", "sealed", "holds"),
        )
    ]


def _executor(spec):
    """The picking simulation's executor (imported only when a pick needs it: it brings SAPIEN)."""
    from biggrasp.plugins.suction.executor import suction_executor

    return suction_executor(spec)
