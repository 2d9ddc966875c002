"""The `Executor` protocol: how the picking simulation moves to a grasp and holds an object with a gripper.

The picking simulation (SAPIEN, with the KUKA iiwa; `biggrasp.sim`) asks a gripper's executor where the
tool centre point (TCP) goes for a grasp its contact model found (`Executor.grasp`), moves the arm there,
then asks it to grip at the pose actually reached (`Executor.grip`), checks after every physics step
whether the grip still holds while the arm lifts and holds (`Executor.holding`), and lets go
(`Executor.release`). Grippers that hold by suction or a soft pad grip through a force-limited
attachment whose limits are their contact model's result at the pose reached, re-evaluated on the
current scene; a parallel jaw grips with simulated fingers, contacts and friction.

A plugin provides its executor through ``GripperDefinition.executor``: ``(spec) -> Executor``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from biggrasp.grasps import GraspPoses, GraspResults


@dataclass(frozen=True)
class Grasp:
    """Where the arm takes the gripper: the surface point O, the approach axis a and the gripping depth.

    Attributes
    ----------
    point : (3,) O, world metres.
    approach : (3,) unit a, world (pointing away from the object; the gripper moves along -a).
    depth_m : how far past O (along -a) the TCP goes at the grip, metres (the chameleon's gripping step S,
        a jaw's fingertip depth; 0 for a cup).
    object_id : the object meant to be picked.
    closing_axis : (3,) unit, perpendicular to a: the TCP's x axis at the grip (a jaw's closing axis), or
        None when the rotation about a is free (an axisymmetric pad or cup).
    pixel : (u, v) of the view the grasp was chosen in, if any.
    quality : the planner's quality of the grasp (NaN when unknown).
    """

    point: np.ndarray
    approach: np.ndarray
    depth_m: float
    object_id: int
    pixel: tuple[int, int] | None = None
    quality: float = float("nan")
    closing_axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        point = np.asarray(self.point, dtype=np.float64).reshape(-1)
        approach = np.asarray(self.approach, dtype=np.float64).reshape(-1)
        if point.shape != (3,) or approach.shape != (3,) or not (np.all(np.isfinite(point)) and np.all(np.isfinite(approach))):
            raise ValueError(f"a grasp needs a finite (3,) point and approach, got {self.point!r} and {self.approach!r}")
        norm = float(np.linalg.norm(approach))
        if norm < 1e-9:
            raise ValueError("the approach axis of a grasp must not be zero")
        if not (np.isfinite(self.depth_m) and self.depth_m >= 0.0):
            raise ValueError(f"depth_m must be >= 0, got {self.depth_m}")
        approach = approach / norm
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "approach", approach)
        if self.closing_axis is not None:
            x = np.asarray(self.closing_axis, dtype=np.float64).reshape(-1)
            if x.shape != (3,) or not np.all(np.isfinite(x)):
                raise ValueError(f"closing_axis must be a finite (3,) vector, got {self.closing_axis!r}")
            x = x - np.dot(x, approach) * approach
            if float(np.linalg.norm(x)) < 1e-6:
                raise ValueError("closing_axis must not be parallel to the approach axis")
            object.__setattr__(self, "closing_axis", x / np.linalg.norm(x))

    def summary(self) -> dict:
        """JSON-ready values."""
        return {
            "point_m": [float(v) for v in self.point],
            "approach": [float(v) for v in self.approach],
            "depth_m": float(self.depth_m),
            "object_id": int(self.object_id),
            "closing_axis": None if self.closing_axis is None else [float(v) for v in self.closing_axis],
            "pixel": None if self.pixel is None else [int(self.pixel[0]), int(self.pixel[1])],
            "quality": None if not np.isfinite(self.quality) else float(self.quality),
        }


@dataclass(frozen=True)
class Grip:
    """What gripping at the reached pose gave.

    Attributes
    ----------
    target : the object now held (>= 1), or 0 when nothing is held.
    pose : the pose reached (G = 1): the TCP, z = -a, world frame.
    result : the contact model's result at that pose (None when it was not evaluated).
    force_limit_n : the most the grip transmits along the approach, newtons (an attachment's limit; the
        jaw's 2 mu F); 0 when nothing is held.
    weight_n : m g of the held object, newtons (0 when nothing is held).
    reason : "" when an object is held, else why not (e.g. "no seal").
    evaluation : JSON-ready numbers of the contact model (and of the executor) at the reached pose.
    handle : the executor's own record of the grip (joint, constraint or finger state).
    """

    target: int
    pose: GraspPoses | None
    result: GraspResults | None
    force_limit_n: float = 0.0
    weight_n: float = 0.0
    reason: str = ""
    evaluation: dict = field(default_factory=dict)
    handle: Any = None

    @property
    def held(self) -> bool:
        return self.target >= 1


@runtime_checkable
class Executor(Protocol):
    """What a gripper plugin's ``executor`` factory ``(spec) -> Executor`` returns.

    ``world`` is the picking simulation's `biggrasp.sim.world.SimWorld`: the PhysX scene with the robot
    (``tcp_T()``, ``tcp_link``), the objects (``bodies``, ids as in the scene document) and ``scene()``,
    the current `biggrasp.scene.Scene`, so an executor can re-evaluate its contact model on where the
    objects are now.

    Attributes
    ----------
    tool : `biggrasp.robots.iiwa14.ToolConfig`, the gripper body on the flange (its collision cylinder
        and the TCP's distance from the flange).
    """

    tool: Any

    def grasp(self, results: GraspResults, index: int) -> Grasp:
        """Where the TCP goes for grasp `index` of the contact model's `results` (its point, axis, depth)."""
        ...

    def prepare(self, world: Any) -> None:
        """Called once on a new world, before any motion: add the gripper's own bodies (fingers), open them."""
        ...

    def grip(self, world: Any, pose: GraspPoses) -> Grip:
        """Engage at the pose reached (G = 1); a `Grip` whose ``target`` is 0 when nothing is held."""
        ...

    def holding(self, world: Any, grip: Grip) -> bool:
        """Whether the grip still holds its object after the last simulation step."""
        ...

    def release(self, world: Any, grip: Grip | None) -> None:
        """Let go of the object (and open again); no effect when nothing is held."""
        ...


EXECUTOR_METHODS = ("grasp", "prepare", "grip", "holding", "release")


def executor_problems(executor: object) -> list[str]:
    """What `executor` lacks of the `Executor` protocol ([] when it satisfies it)."""
    problems = [f"no method {name}()" for name in EXECUTOR_METHODS if not callable(getattr(executor, name, None))]
    if not hasattr(executor, "tool"):
        problems.append("no attribute 'tool'")
    return problems
