"""The suction cup in the picking simulation: a force-limited attachment whose limit is the vacuum's pull.

At the grip, the cup is evaluated with `SuctionContactModel.evaluate` at the TCP the arm reached (the lip's
centre; approach = -TCP z) on the scene rebuilt from the simulated poses. Where the lip seals on an object
(and the lip rests within 3 mm of the surface found along the axis) the object hangs on a D6 drive at the
lip's centre whose force limit is the model's holding force (V = ΔP π r², 42.4 N at the defaults) on each
linear axis and V r / 2 as torque (the bending limit of a lip pressed all round, `cup_wrench_rows`); else
nothing is held ("no seal").

Approximations: the cup's friction limit μ V and its peel (bending) limit are not separate axes of the
attachment: every linear axis gets V, every turn V r / 2.
"""

from __future__ import annotations

import numpy as np

from biggrasp.executor import Grasp
from biggrasp.grasps import GraspResults
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.sim.attachment import AttachmentConfig
from biggrasp.sim.executor import AttachmentExecutor


def suction_tool(spec: SuctionSpec) -> ToolConfig:
    """The cup's rod on the flange: a cylinder of the lip's radius, 100 mm long, and the cup (its cone height)
    beyond it, which is soft and no collision shape."""
    return ToolConfig(body_radius_m=spec.cup_radius_m, body_length_m=0.100, pad_length_m=spec.cone_height_m, body_mass_kg=0.2)


class SuctionExecutor(AttachmentExecutor):
    """The vacuum cup on the flange.

    Parameters
    ----------
    spec : the cup's parameters.
    config : the attachment.
    device : Warp device of the contact model.
    contact_tolerance_m : the lip must rest within this of the surface along the axis, metres.
    """

    def __init__(self, spec: SuctionSpec, config: AttachmentConfig | None = None, device: str = "cpu", contact_tolerance_m: float = 0.003) -> None:
        from biggrasp.plugins.suction.model import SuctionContactModel

        self.spec = spec
        super().__init__(SuctionContactModel(spec, device), suction_tool(spec), 0.5 * spec.cup_radius_m, config, contact_tolerance_m)

    def grasp(self, results: GraspResults, index: int) -> Grasp:
        """The lip's centre on the surface point of the label, along its axis, no depth (the cup is compliant)."""
        return Grasp(
            point=np.asarray(results.poses.position[index], dtype=np.float64),
            approach=np.asarray(results.poses.approach[index], dtype=np.float64),
            depth_m=0.0,
            object_id=int(results.target[index]),
        )

    def gap_m(self, result: GraspResults, tcp_T: np.ndarray) -> float:
        centre = np.asarray(result.extras["centre_m"][0], dtype=np.float64)
        return float(np.dot(tcp_T[:3, 3] - centre, result.poses.approach[0]))


def suction_executor(spec: SuctionSpec) -> SuctionExecutor:
    """The plugin's executor factory ``(spec) -> Executor``."""
    return SuctionExecutor(spec)
