"""The `Executor` protocol: how the picking simulation holds an object with a gripper.

The picking simulation (SAPIEN, with the KUKA iiwa) moves the gripper to a planned pose, then asks the
gripper's executor to grip, checks each step whether the grip still holds while the arm lifts, and
releases. Grippers that hold by suction or a soft pad grip through a force-limited attachment whose
limits are their contact model's result at the pose actually reached, re-evaluated on the current scene;
a parallel jaw grips with simulated fingers, contacts and friction. This module states the contract;
the simulation and the executors arrive with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from biggrasp.grasps import GraspPoses, GraspResults


@dataclass(frozen=True)
class Grip:
    """An engaged grip.

    Attributes
    ----------
    target : the object id held (>= 1).
    pose : the grasp pose reached (G = 1), world frame.
    result : the contact model's result at that pose; its `wrench` limits (or `force_n` along the
        approach) bound what an attachment may transmit.
    handle : the simulation's own record of the grip (joint, constraint or finger state).
    """

    target: int
    pose: GraspPoses
    result: GraspResults
    handle: Any = None


@runtime_checkable
class Executor(Protocol):
    """What a gripper plugin's ``executor`` factory ``(spec) -> Executor`` returns.

    ``world`` is the picking simulation's handle: the SAPIEN scene with the robot, the objects (ids as in
    the scene document) and the current `biggrasp.scene.Scene`, so an executor can re-evaluate its
    contact model on where the objects are now.
    """

    def grip(self, world: Any, pose: GraspPoses) -> Grip | None:
        """Engage at the pose reached (G = 1): the grip, or None when the gripper holds nothing there."""
        ...

    def holding(self, world: Any, grip: Grip) -> bool:
        """Whether the grip still holds its object after the last simulation step."""
        ...

    def release(self, world: Any, grip: Grip) -> None:
        """Let go of the object."""
        ...
