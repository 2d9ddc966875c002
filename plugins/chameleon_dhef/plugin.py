"""Registers the chameleon gripper through the same hook as any third-party plugin."""

from __future__ import annotations

from biggrasp.registry import GripperDefinition


def biggrasp_grippers() -> list[GripperDefinition]:
    from biggrasp.plugins.chameleon_dhef.head import chameleon_head
    from biggrasp.plugins.chameleon_dhef.maps import chameleon_map_specs
    from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    return [
        GripperDefinition(
            executor=_executor,
            name="chameleon_dhef",
            spec_model=ChameleonSpec,
            contact_model=ChameleonContactModel,
            map_specs=chameleon_map_specs,
            default_metric="mass_centre",  # the paper's eq. 20
            network_head=chameleon_head,
            description="FESTO DHEF-20 chameleon-tongue soft pad (BIG-Net eqs. 5-20)",
            # D, Q, S and F_z as in the paper's dataset, plus the seal and whether the grasp lifts its target; quality_basic is exp(-(1 - F_z / max F_z))
            # and the three force terms are diagnostics, so datasets leave them out.
            dataset_maps=("direction", "quality", "step", "force_z", "sealed", "holds"),
        )
    ]


def _executor(spec):
    """The picking simulation's executor (imported only when a pick needs it: it brings SAPIEN)."""
    from biggrasp.plugins.chameleon_dhef.executor import chameleon_executor

    return chameleon_executor(spec)
