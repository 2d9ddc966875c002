"""Simulated picking: the KUKA iiwa with a gripper in SAPIEN (PhysX on the CPU), one attempt at a time.

- `world.SimWorld`: the settled pile, the table and the arm in one PhysX scene; PD drives follow
  trajectories; the pose actually reached is read back.
- `attachment` / `executor`: the force-limited attachment and the executor shared by grippers that hold
  through one (a soft pad, a suction cup); each plugin's own executor comes through its
  ``GripperDefinition.executor`` (`biggrasp.executor.Executor`).
- `pick`: `PickSimulation` / `pick_once`: plan, approach, grip, lift, hold, with a reason for every failure.
- `planners`: random, centroid and oracle grasp choices, labelling only the pixels they need.
- `rounds`: clutter-removal rounds; `benchmark`: rounds in worker processes, rates with Wilson intervals.
- `reach`: `ArmReach`, the motions an attempt starts with, without physics (`biggrasp plan --reach`).

Heavy modules (SAPIEN, Pinocchio, Warp) are imported where they are used.
"""

from biggrasp.executor import Executor, Grasp, Grip
from biggrasp.sim.attachment import AttachmentConfig
from biggrasp.sim.pick import REASONS, PickConfig, PickResult, PickSimulation, pick_once
from biggrasp.sim.world import SimConfig, SimWorld

__all__ = [
    "AttachmentConfig",
    "Executor",
    "Grasp",
    "Grip",
    "PickConfig",
    "PickResult",
    "PickSimulation",
    "REASONS",
    "SimConfig",
    "SimWorld",
    "pick_once",
]
