"""Executors that hold through a force-limited attachment: the shared part of a soft pad's and a cup's executor.

An `AttachmentExecutor` is asked to grip once the arm has reached the grip pose: it evaluates its gripper's
contact model (`ContactModel.evaluate`) along the TCP pose actually reached, at the grasp's depth back from
the TCP (where its label was posed: the surface point the TCP was sent that far past), on the scene rebuilt
from the simulated object poses, and holds the object the model says the gripper rests on through a
`ForceLimitedAttachment` whose force limit is the model's holding force there (``GraspResults.force_n``)
and whose torque limit is that force times the gripper's `lever_m`. While the arm moves it is asked, every
physics step, whether it still holds (`holding`); the object has slipped once it lags more than the
attachment's tolerances behind its gripped pose.

A plugin's executor subclasses it and says where its TCP goes for a grasp of its labels (`grasp`) and how
far the TCP rests from the surface the model found (`gap_m`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from biggrasp.executor import Grasp, Grip
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.sim.attachment import AttachmentConfig, ForceLimitedAttachment

NO_SEAL = "no seal"


def reached_pose(tcp_T: np.ndarray) -> GraspPoses:
    """The grasp pose (G = 1) of a TCP pose (4, 4): position the TCP, approach a = -TCP z, x the TCP's x."""
    R = np.asarray(tcp_T, dtype=np.float64)[:3, :3]
    frame = np.stack([R[:, 0], -R[:, 1], -R[:, 2]], axis=-1)  # x kept, z = -z, y = z x x (right-handed)
    return GraspPoses(np.asarray(tcp_T, dtype=np.float64)[:3, 3][None], frame[None])


def grasp_point_pose(pose: GraspPoses, depth_m: float) -> GraspPoses:
    """A reached TCP pose (G = 1) moved back along its approach by `depth_m` (>= 0): where the grasp's label was
    posed when the TCP was sent `depth_m` past the label's surface point."""
    if not (np.isfinite(depth_m) and depth_m >= 0.0):
        raise ValueError(f"depth_m must be >= 0, got {depth_m}")
    if depth_m == 0.0:
        return pose
    return GraspPoses(pose.position + float(depth_m) * pose.approach, pose.rotation)


class AttachmentExecutor(ABC):
    """A gripper held by a force-limited attachment at the TCP (see the module docstring).

    Parameters
    ----------
    model : the gripper's contact model (its `evaluate` runs at the reached pose).
    tool : `biggrasp.robots.iiwa14.ToolConfig` of the gripper body.
    lever_m : torque limit = force limit x this, metres (a pad's rim radius).
    config : the attachment's springs and slip tolerances.
    contact_tolerance_m : the gripper's face must be within this of the surface the model finds along its
        axis (`gap_m` at most this), metres.
    """

    def __init__(self, model, tool, lever_m: float, config: AttachmentConfig | None = None, contact_tolerance_m: float = 0.003) -> None:
        self.model = model
        self.tool = tool
        self.lever_m = float(lever_m)
        self.config = config or AttachmentConfig()
        self.contact_tolerance_m = float(contact_tolerance_m)

    # -- what a plugin says -------------------------------------------------------------------------

    @abstractmethod
    def grasp(self, results: GraspResults, index: int) -> Grasp:
        """Where the TCP goes for grasp `index` of the contact model's `results`."""

    @abstractmethod
    def gap_m(self, result: GraspResults, tcp_T: np.ndarray) -> float:
        """How far (metres, along the approach) the TCP rests short of the surface the model found at it."""

    # -- the protocol -------------------------------------------------------------------------------

    def prepare(self, world) -> None:
        """Nothing to add: the pad or cup is the tool body's end and the attachment."""

    def grip(self, world, pose: GraspPoses | None, depth_m: float) -> Grip:
        """Engage at the reached pose `pose` (None: the TCP's). `depth_m`: how far past its surface point the
        TCP was sent (the grasp's depth, `Grasp.depth_m`), metres: the model is evaluated along the reached axis
        that far back from the TCP, at the point the grasp's label was posed at. Evaluated at the TCP itself, up to
        30 mm inside the object for a pad, the model's search for the surface along a tilted axis may meet the
        height field elsewhere or not at all, and find no contact where the label along the same axis did."""
        tcp = world.tcp_T()
        pose = reached_pose(tcp) if pose is None else pose
        if pose.approach[0, 2] <= 0.0:
            return Grip(0, pose, None, reason=NO_SEAL, evaluation={"note": "the tool points upwards"})
        result = self.model.evaluate(world.scene(), grasp_point_pose(pose, depth_m))
        row = result.row(0)
        gap = self.gap_m(result, tcp)
        row["gap_m"] = gap
        target = int(result.target[0])
        force = float(result.force_n[0])
        if gap > self.contact_tolerance_m or not bool(result.contact[0]) or target < 1 or target not in world.bodies or force <= 0.0:
            return Grip(0, pose, result, reason=NO_SEAL, evaluation=row)
        weight = float(world.bodies[target].model.mass_kg) * STANDARD_GRAVITY_M_S2
        attachment = ForceLimitedAttachment(world, target, force, force * self.lever_m, self.config)
        return Grip(target, pose, result, force_limit_n=force, weight_n=weight, evaluation=row, handle=attachment)

    def holding(self, world, grip: Grip) -> bool:
        attachment = grip.handle
        return attachment is not None and attachment.drive is not None and not attachment.slipped()

    def release(self, world, grip: Grip | None) -> None:
        if grip is not None and grip.handle is not None and grip.handle.drive is not None:
            grip.handle.remove()
