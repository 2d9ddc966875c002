"""The entry point biggrasp loads: one hook that registers the gripper."""

from biggrasp.registry import GripperDefinition


def biggrasp_grippers():
    from biggrasp_gecko_pad.maps import pad_head, pad_maps
    from biggrasp_gecko_pad.model import GeckoPadModel
    from biggrasp_gecko_pad.spec import GeckoPadSpec

    return [
        GripperDefinition(
            name="gecko_pad",
            spec_model=GeckoPadSpec,
            contact_model=GeckoPadModel,
            map_specs=pad_maps,
            default_metric="wrench_resistance",
            network_head=pad_head,
            reports_wrench=True,
            dataset_maps=("quality", "contact", "approach"),
            description="gecko-inspired dry-adhesive pad, 30 mm square",
        )
    ]
