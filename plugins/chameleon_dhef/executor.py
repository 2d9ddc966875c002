"""The chameleon pad in the picking simulation: a force-limited attachment whose limit is F_z at the reached pose.

At the grip, the pad is evaluated with `ChameleonContactModel.evaluate` along the axis the arm reached
(approach = -TCP z) at the grasp's gripping step S back from the TCP (the surface point its label was posed
at; `AttachmentExecutor.grip`), on the scene rebuilt from the simulated poses. If the face rests more than
3 mm short of the surface the model finds along that axis, or the target is the table, or F_z <= 0,
nothing is held ("no seal"); otherwise the target hangs on a D6 drive at the pad's centre whose force
limit is F_z on each linear axis and F_z x R_G as torque (`biggrasp.sim.executor.AttachmentExecutor`).
"""

from __future__ import annotations

import numpy as np

from biggrasp.executor import Grasp
from biggrasp.grasps import GraspResults
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.sim.attachment import AttachmentConfig
from biggrasp.sim.executor import AttachmentExecutor


class ChameleonExecutor(AttachmentExecutor):
    """The DHEF-20 pad on the flange (`ToolConfig`'s defaults are its body).

    Parameters
    ----------
    spec : the pad's parameters.
    config : the attachment.
    device : Warp device of the contact model.
    contact_tolerance_m : the pad's face must be within this of the surface along the axis, metres.
    """

    def __init__(self, spec: ChameleonSpec, config: AttachmentConfig | None = None, device: str = "cpu", contact_tolerance_m: float = 0.003) -> None:
        from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel

        self.spec = spec
        # The tool: the DHEF-20's body (35 mm across, 100 mm) and the pad's altitude H beyond it.
        tool = ToolConfig(pad_length_m=spec.pad_height_m)
        super().__init__(ChameleonContactModel(spec, device), tool, spec.bottom_radius_m, config, contact_tolerance_m)

    def grasp(self, results: GraspResults, index: int) -> Grasp:
        """O where the approach line meets the surface, the label's axis, the gripping step S past O."""
        extras = results.extras
        return Grasp(
            point=np.asarray(extras["grasp_point_m"][index], dtype=np.float64),
            approach=np.asarray(results.poses.approach[index], dtype=np.float64),
            depth_m=max(0.0, float(extras["step_m"][index])),
            object_id=int(results.target[index]),
        )

    def gap_m(self, result: GraspResults, tcp_T: np.ndarray) -> float:
        # The model finds the surface along the reached axis (from the grasp's surface point); the pad's face
        # rests `lift_m` above the point it found when it cannot go deeper.
        approach = result.poses.approach[0]
        point = np.asarray(result.extras["grasp_point_m"][0], dtype=np.float64)
        return float(np.dot(tcp_T[:3, 3] - point, approach)) - float(result.extras["lift_m"][0])


def chameleon_executor(spec: ChameleonSpec) -> ChameleonExecutor:
    """The plugin's executor factory ``(spec) -> Executor``."""
    return ChameleonExecutor(spec)
