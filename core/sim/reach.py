"""Whether the arm can make a grasp, without a physics simulation: the motions an attempt would start with.

`ArmReach` holds the arm's kinematics with the gripper's tool, the robot's base transform, the home posture
and, where a scene is given, the collision model of its objects and the table. `ArmReach.check` plans a
grasp's motions (`biggrasp.robots.motion.plan_approach`): inverse kinematics of the pre-grasp, the straight
approach along the grasp's axis and, with a scene, the collision checks of both against the objects where
they were last placed and the table. Without a scene only the kinematics are checked (a depth image alone
says nothing of what the arm's links would touch). `biggrasp plan --reach` checks each grasp from the home
posture against the scene document's poses; `PickSimulation` plans every attempt through an `ArmReach` of
its own, its objects placed where the simulation has them and from the arm's joints at the time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from biggrasp.objects.model import ObjectModel
from biggrasp.robots.collision import SceneCollision
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.robots.kinematics import ArmKinematics
from biggrasp.robots.motion import ApproachPlan, MotionFailure, plan_approach, tool_pose
from biggrasp.scene.scene import Scene
from biggrasp.scene.settle import TABLE_THICKNESS_M

if TYPE_CHECKING:
    from biggrasp.sim.pick import PickConfig


def home_configuration(kinematics: ArmKinematics, base_T: np.ndarray, home_tcp_m) -> np.ndarray:
    """(7,) joint angles of the home posture: the TCP at `home_tcp_m` (world metres), tool pointing down.
    ValueError where the arm cannot take it."""
    home = kinematics.solve(np.linalg.inv(base_T) @ tool_pose(np.array(home_tcp_m, dtype=np.float64), np.array([0.0, 0.0, -1.0])), axis_only=True)
    if not home.success:
        raise ValueError(f"the home TCP position {tuple(home_tcp_m)} is out of reach: {home.reason}")
    return home.q


class ArmReach:
    """The arm's motions to grasps, against a scene's objects where given.

    Parameters
    ----------
    tool : the gripper's body on the flange (`Executor.tool`).
    config : the robot's placement, IK, motions, home posture and collision margin (`PickConfig`'s).
    scene : its table and its objects, placed at their poses in the scene document (None: kinematics only).
    parts_of : model -> its convex pieces (`ScenePipeline.collision_parts`); needed with `scene`.

    Attributes
    ----------
    kinematics : `ArmKinematics` of the arm with `tool`.
    base_T : (4, 4) robot base -> world.
    q_home : (7,) joint angles of the home posture, radians (`home_configuration`).
    collision : the `SceneCollision` of the scene (None without one).
    """

    def __init__(self, tool: ToolConfig, config: PickConfig | None = None, scene: Scene | None = None,
                 parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]] | None = None) -> None:
        if config is None:
            from biggrasp.sim.pick import PickConfig  # pick plans through this module

            config = PickConfig()
        self.config = config
        self.parts_of = parts_of
        self.kinematics = ArmKinematics(tool, config.ik)
        self.base_T = config.placement.base_T()
        self.q_home = home_configuration(self.kinematics, self.base_T, config.home_tcp_m)
        self.collision = None
        if scene is not None:
            if parts_of is None:
                raise ValueError("a scene's collision checks need parts_of (the objects' convex pieces)")
            self.collision = SceneCollision(self.kinematics, self.base_T, scene.table_size_m, TABLE_THICKNESS_M, config.collision_margin_m)
            self.place({obj.id: (model, np.asarray(obj.T)) for obj, model in zip(scene.document.objects, scene.models)})

    def place(self, objects: Mapping[int, tuple[ObjectModel, np.ndarray]]) -> None:
        """The scene's objects, replacing those placed before: object id (>= 1) -> (its model, (4, 4) object ->
        world pose)."""
        if self.collision is None:
            raise ValueError("objects are placed only where the reach was given a scene (its table and collision model)")
        self.collision.set_objects({oid: self.parts_of(model) for oid, (model, _) in objects.items()}, {oid: T for oid, (_, T) in objects.items()})

    def check(self, point: np.ndarray, approach: np.ndarray, depth_m: float = 0.0, target_id: int = 0,
              closing_axis: np.ndarray | None = None, q_start: np.ndarray | None = None) -> ApproachPlan | MotionFailure:
        """The motions to a grasp at `point` (3,) world metres, approached along -`approach` (3,) unit, pointing
        out of the surface, the TCP `depth_m` past the point at the grip; `target_id` the object gripped (>= 1;
        0: none known, every object is an obstacle), `closing_axis` (3,) the TCP's x at the grip for a jaw (None:
        free about the tool axis), from the joints `q_start` (7,) radians (None: the home posture). A
        `MotionFailure` says why the arm cannot (unreachable, collision)."""
        return plan_approach(self.kinematics, self.collision, self.q_home if q_start is None else q_start, self.base_T,
                             np.asarray(point, dtype=np.float64), np.asarray(approach, dtype=np.float64), float(depth_m), int(target_id),
                             self.config.motion, closing_axis=None if closing_axis is None else np.asarray(closing_axis, dtype=np.float64))
