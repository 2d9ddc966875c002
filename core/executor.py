"""The `Executor` protocol: how the picking simulation moves to a grasp and holds an object with a gripper.

The picking simulation (SAPIEN, with the KUKA iiwa; `biggrasp.sim`) asks a gripper's executor where the
tool centre point (TCP) goes for a grasp its contact model found (`Executor.grasp`), moves the arm there,
then asks it to grip at the pose actually reached, telling it the grasp's depth (`Executor.grip`), checks
after every physics step whether the grip still holds while the arm lifts and holds (`Executor.holding`),
and lets go (`Executor.release`). Grippers that hold by suction or a soft pad grip through a force-limited
attachment whose limits are their contact model's result at the pose reached, re-evaluated on the
current scene; a parallel jaw grips with simulated fingers, contacts and friction.

A plugin provides its executor through ``GripperDefinition.executor``: ``(spec) -> Executor``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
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

    def grip(self, world: Any, pose: GraspPoses, depth_m: float) -> Grip:
        """Engage at the pose reached; a `Grip` whose ``target`` is 0 when nothing is held.

        Called once the arm has followed the approach, with

        - ``pose``: the TCP pose actually reached (G = 1, approach a = -TCP z, world frame), which may differ
          from the planned one by the arm's tracking error;
        - ``depth_m``: the depth of the grasp attempted (its `Grasp.depth_m`: the one this executor's `grasp`
          gave, or a planner's, such as a network's predicted step), metres, >= 0: how far past the grasp's
          surface point, along -a, the TCP was sent. A gripper whose contact model was evaluated at the
          surface point (a pad, a cup) evaluates it again ``depth_m`` back along the reached approach from
          ``pose``, where the grasp's label was posed; a jaw whose simulated fingers close where the arm
          brought them may ignore it.

        It is passed positionally: ``grip(world, pose, depth_m)``.
        """
        ...

    def holding(self, world: Any, grip: Grip) -> bool:
        """Whether the grip still holds its object after the last simulation step."""
        ...

    def release(self, world: Any, grip: Grip | None) -> None:
        """Let go of the object (and open again); no effect when nothing is held."""
        ...


EXECUTOR_METHODS = ("grasp", "prepare", "grip", "holding", "release")


GRIP_PARAMETERS = ("world", "pose", "depth_m")


def executor_problems(executor: object) -> list[str]:
    """What `executor` lacks of the `Executor` protocol ([] when it satisfies it): a method missing, no
    ``tool``, or a ``grip`` that cannot be called as ``grip(world, pose, depth_m)`` (`grip_problems`)."""
    problems = [f"no method {name}()" for name in EXECUTOR_METHODS if not callable(getattr(executor, name, None))]
    if not hasattr(executor, "tool"):
        problems.append("no attribute 'tool'")
    if callable(getattr(executor, "grip", None)):
        problems += grip_problems(executor.grip)
    return problems


def executor_class_problems(cls: type) -> list[str]:
    """What an executor class (a plugin's ``executor`` factory that is the class itself) lacks of the protocol,
    checked without making one: its methods and `grip`'s signature (``tool`` is set on an instance)."""
    problems = [f"no method {name}()" for name in EXECUTOR_METHODS if not callable(getattr(cls, name, None))]
    if callable(getattr(cls, "grip", None)):
        bound = isinstance(inspect.getattr_static(cls, "grip"), (staticmethod, classmethod))
        problems += grip_problems(cls.grip, unbound=not bound)
    return problems


def grip_problems(grip: Callable[..., Any], *, unbound: bool = False) -> list[str]:
    """Why `grip` cannot be called as the protocol calls it, ``grip(world, pose, depth_m)`` positionally ([]
    when it can). `unbound`: `grip` is the function on an executor class, taking ``self`` first."""
    try:
        signature = inspect.signature(grip)
    except (TypeError, ValueError):
        return []  # a builtin without a signature: nothing to check here
    taken = ("self",) * unbound + GRIP_PARAMETERS
    try:
        signature.bind(*taken)
    except TypeError:
        positional = [p for p in signature.parameters.values() if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        varargs = any(p.kind == p.VAR_POSITIONAL for p in signature.parameters.values())
        if len(positional) < len(taken) and not varargs:
            missing = GRIP_PARAMETERS[max(0, len(positional) - unbound) :]
            keyword_only = [name for name in missing if name in signature.parameters]
            if keyword_only:
                return [f"grip{signature} takes {', '.join(keyword_only)} by keyword only: the protocol calls grip(world, pose, depth_m) positionally"]
            return [f"grip{signature} has no parameter for {', '.join(missing)}: the protocol calls grip(world, pose, depth_m) "
                    "(depth_m: the grasp's depth, metres)"]
        return [f"grip{signature} cannot be called as grip(world, pose, depth_m): it requires more arguments"]
    return []
