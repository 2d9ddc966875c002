"""Whether the arm can make a grasp, without a physics simulation: the motions an attempt would start with.

`ArmReach.check` plans, from the arm's home posture, what `PickSimulation.plan` plans before an attempt
(`biggrasp.robots.motion.plan_approach`): inverse kinematics of the pre-grasp, the straight approach along
the grasp's axis and, where a scene is given, the collision checks of both against its objects (at their
poses in the scene document) and the table. Without a scene only the kinematics are checked (a depth image
alone says nothing of what the arm's links would touch). `biggrasp plan --reach` reports it per grasp.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from biggrasp.objects.model import ObjectModel
from biggrasp.robots.collision import SceneCollision
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.robots.kinematics import ArmKinematics
from biggrasp.robots.motion import ApproachPlan, MotionFailure, plan_approach, tool_pose
from biggrasp.scene.scene import Scene
from biggrasp.scene.settle import TABLE_THICKNESS_M
from biggrasp.sim.pick import PickConfig


def home_configuration(kinematics: ArmKinematics, base_T: np.ndarray, home_tcp_m) -> np.ndarray:
    """(7,) joint angles of the home posture: the TCP at `home_tcp_m` (world metres), tool pointing down.
    ValueError where the arm cannot take it."""
    home = kinematics.solve(np.linalg.inv(base_T) @ tool_pose(np.array(home_tcp_m, dtype=np.float64), np.array([0.0, 0.0, -1.0])), axis_only=True)
    if not home.success:
        raise ValueError(f"the home TCP position {tuple(home_tcp_m)} is out of reach: {home.reason}")
    return home.q


class ArmReach:
    """The arm's motions to grasps, from its home posture, against a scene's objects where given.

    Parameters
    ----------
    tool : the gripper's body on the flange (`Executor.tool`).
    config : the robot's placement, IK, motions, home posture and collision margin (`PickConfig`'s).
    scene : the objects at their poses (None: kinematics only).
    parts_of : model -> its convex pieces (`ScenePipeline.collision_parts`); needed with `scene`.
    """

    def __init__(self, tool: ToolConfig, config: PickConfig | None = None, scene: Scene | None = None,
                 parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]] | None = None) -> None:
        self.config = config or PickConfig()
        cfg = self.config
        self.kinematics = ArmKinematics(tool, cfg.ik)
        self.base_T = cfg.placement.base_T()
        self.q_home = home_configuration(self.kinematics, self.base_T, cfg.home_tcp_m)
        self.collision = None
        if scene is not None:
            if parts_of is None:
                raise ValueError("a scene's collision checks need parts_of (the objects' convex pieces)")
            self.collision = SceneCollision(self.kinematics, self.base_T, scene.table_size_m, TABLE_THICKNESS_M, cfg.collision_margin_m)
            objects = list(zip(scene.document.objects, scene.models))
            self.collision.set_objects({obj.id: parts_of(model) for obj, model in objects}, {obj.id: np.asarray(obj.T) for obj, _ in objects})

    def check(self, point: np.ndarray, approach: np.ndarray, depth_m: float = 0.0, target_id: int = 0,
              closing_axis: np.ndarray | None = None) -> ApproachPlan | MotionFailure:
        """The motions to a grasp at `point` (3,) world metres, approached along -`approach` (3,) unit, pointing
        out of the surface, the TCP `depth_m` past the point at the grip; `target_id` the object gripped (>= 1;
        0: none known, every object is an obstacle), `closing_axis` (3,) the TCP's x at the grip for a jaw (None:
        free about the tool axis). A `MotionFailure` says why the arm cannot (unreachable, collision)."""
        return plan_approach(self.kinematics, self.collision, self.q_home, self.base_T, np.asarray(point, dtype=np.float64),
                             np.asarray(approach, dtype=np.float64), float(depth_m), int(target_id), self.config.motion,
                             closing_axis=None if closing_axis is None else np.asarray(closing_axis, dtype=np.float64))
