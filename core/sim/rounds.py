"""A clutter-removal round (VGN/GIGA's protocol): render the pile, plan a grasp, pick, until the pile is clear,
two attempts in a row have failed, or no grasp is found.

A failed attempt often leaves the pile as it was (an unreachable pose or a colliding approach moves nothing, a
cup that does not seal hardly does), and a planner that sees the same pile chooses the same grasp again: the
round would then end on one grasp tried twice. So the grasps that failed on the pile as it still is (no object
moved more than `UNCHANGED_M` or turned more than `UNCHANGED_RAD` since they were tried) keep the planner off
their spots: no pixel of the same object whose surface point lies within `RETRY_DISTANCE_M` of a failed
grasp's point (`retry_exclusion`). Once the pile changes, they are forgotten.

Before an attempt, the arm's motions to the chosen grasp are planned on the pile as it is (IK and collision
checks, `PickSimulation.plan`), as a robot's motion planner does before it moves: a grasp the arm cannot make
(unreachable, or its approach collides) is not attempted; it is set aside as a rejected grasp (kept off like
a failed one, on this pile) and the planner asked again, up to `replans` times (`choose_planned`). Only when
every one of those grasps is rejected is the last attempted, and it fails with its reason, nothing moving.
A rejected grasp is not an attempt; the attempt it preceded records it. Where the arm cannot reach a grasp,
it is the orientation it cannot take, so the rest of that object's surface facing the same way (normals
within `FACING_RAD` of its approach) is kept off as well (`turned_down_exclusion`). Turned-down grasps are
remembered with the failed ones (`PileMemory`) until the pile changes.

Wall time is added up by stage: ``rendering`` (the depth view of the simulated poses), ``labelling`` (the
planner's labels of the pixels it needs, and the gripper's evaluation at each reached pose), ``planning``
(choosing the grasp, IK, collision checks), ``physics`` (PhysX steps) and ``setup`` (building the
simulation).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from biggrasp.executor import Executor, Grasp
from biggrasp.robots.motion import UNREACHABLE, ApproachPlan, MotionFailure
from biggrasp.scene.scene import Scene
from biggrasp.sim.pick import PickConfig, PickResult, PickSimulation
from biggrasp.sim.planners import Choice, Planner

STAGES = ("rendering", "labelling", "planning", "physics", "setup")
CLEAR, TWO_FAILURES, NO_GRASP, ATTEMPT_LIMIT = "clear", "two failures", "no grasp", "attempt limit"
# A pile whose objects all moved less than this (metres, radians) during an attempt is the pile it was.
UNCHANGED_M, UNCHANGED_RAD = 0.002, math.radians(2.0)
# A grasp that failed on the pile as it still is keeps the planner this far from its point, on its object.
RETRY_DISTANCE_M = 0.01
# Grasps the motion planner may turn down before an attempt is made with the next one (the benchmark's default).
REPLANS = 3
# An unreachable grasp's orientation is what the arm cannot take: its object's surface facing within this of its
# approach is kept off too (a flat face whose pixels all share one normal is then left at once, not 1 cm at a time).
FACING_RAD = math.radians(15.0)


def pile_unchanged(before: dict[int, np.ndarray], after: dict[int, np.ndarray]) -> bool:
    """Whether two snapshots of the objects' (4, 4) world poses (`PickSimulation.object_poses`) are the same
    pile: the same objects, none moved more than `UNCHANGED_M` or turned more than `UNCHANGED_RAD`."""
    if sorted(before) != sorted(after):
        return False
    for oid, T in before.items():
        U = after[oid]
        turn = math.acos(max(-1.0, min(1.0, (float(np.trace(T[:3, :3].T @ U[:3, :3])) - 1.0) / 2.0)))
        if float(np.linalg.norm(U[:3, 3] - T[:3, 3])) > UNCHANGED_M or turn > UNCHANGED_RAD:
            return False
    return True


def still_failed(failed: list[Grasp], grasp: Grasp, success: bool, before: dict[int, np.ndarray], after: dict[int, np.ndarray]) -> list[Grasp]:
    """The grasps that failed on the pile as it is after an attempt with `grasp`: none after a success or where
    the pile changed (`pile_unchanged` of the poses `before` and `after` it), else `failed` and `grasp`."""
    if success or not pile_unchanged(before, after):
        return []
    return [*failed, grasp]


def retry_exclusion(view, failed: list[Grasp]) -> np.ndarray | None:
    """(H, W) bool: the pixels of `view` a planner must not choose after the `failed` grasps (see the module
    docstring); None when there are none."""
    if not failed:
        return None
    return _near(view, failed)


def _near(view, grasps: Sequence[Grasp]) -> np.ndarray:
    """(H, W) bool: the pixels of each grasp's object whose surface point lies within `RETRY_DISTANCE_M` of its point."""
    points = view.points_world()
    exclude = np.zeros(view.mask.shape, bool)
    for grasp in grasps:
        near = np.linalg.norm(points - np.asarray(grasp.point, dtype=np.float64), axis=-1) <= RETRY_DISTANCE_M  # NaN (no hit): False
        exclude |= near & (view.object_ids == grasp.object_id)
    return exclude


@dataclass(frozen=True)
class Rejected:
    """A planner's grasp whose motions could not be planned on the pile as it was (`MotionFailure`'s reason,
    stage and detail); nothing moved."""

    grasp: Grasp
    reason: str
    stage: str
    detail: str

    def summary(self) -> dict:
        """JSON-ready, as an attempt's record keeps it."""
        return {"grasp": self.grasp.summary(), "reason": self.reason, "stage": self.stage, "detail": self.detail}


def turned_down_exclusion(view, turned_down: Sequence[Rejected]) -> np.ndarray | None:
    """(H, W) bool: the pixels of `view` a planner must not choose after the `turned_down` grasps: those of
    `retry_exclusion` (the grasp's object within `RETRY_DISTANCE_M` of its point) and, for an unreachable
    one, every pixel of its object whose surface normal is within `FACING_RAD` of its approach; None when
    there are none."""
    if not turned_down:
        return None
    exclude = _near(view, [r.grasp for r in turned_down])
    normals = view.normals.astype(np.float64)
    for r in turned_down:
        if r.reason == UNREACHABLE:
            facing = normals @ np.asarray(r.grasp.approach, dtype=np.float64) >= math.cos(FACING_RAD)
            exclude |= facing & (view.object_ids == r.grasp.object_id)
    return exclude


@dataclass(frozen=True)
class PileMemory:
    """What a round remembers of the pile as it still is: the grasps that failed on it and those the motion
    planner turned down; forgotten after a success or once the pile changes (`after`)."""

    failed: tuple[Grasp, ...] = ()
    turned_down: tuple[Rejected, ...] = ()

    def exclusion(self, view, rejected: Sequence[Rejected] = ()) -> np.ndarray | None:
        """(H, W) bool, the pixels a planner must not choose, with `rejected` (grasps just turned down) too;
        None when nothing is remembered."""
        masks = [m for m in (retry_exclusion(view, list(self.failed)), turned_down_exclusion(view, [*self.turned_down, *rejected])) if m is not None]
        if not masks:
            return None
        return masks[0] if len(masks) == 1 else masks[0] | masks[1]

    def after(self, grasp: Grasp, rejected: Sequence[Rejected], success: bool, before: dict[int, np.ndarray], after: dict[int, np.ndarray]) -> PileMemory:
        """The memory after an attempt with `grasp` (turned down before it: `rejected`), the objects' poses
        `before` and `after` it (`still_failed`'s rule)."""
        failed = still_failed(list(self.failed), grasp, success, before, after)
        if not failed:
            return PileMemory()
        return PileMemory(tuple(failed), (*self.turned_down, *rejected))


@dataclass(frozen=True)
class Planned:
    """`choose_planned`'s answer: the planner's last choice, its motions (`ApproachPlan`, or the
    `MotionFailure` of a grasp attempted although rejected; None where there is no grasp), the grasps
    turned down before it, the pixels labelled for all of them and the wall seconds spent choosing
    (labels) and planning (motions)."""

    choice: Choice
    plan: ApproachPlan | MotionFailure | None
    rejected: tuple[Rejected, ...]
    labelled: int
    choosing_s: float
    planning_s: float


class LabelledOnce:
    """`model` whose `label(view, scene)` of the same view and scene objects is made once and then returned
    as made (labels depend on nothing else). Everything else is `model`'s. It lives for one `choose_planned`
    call, in which nothing moves: a planner that labels the whole view (the oracle) and is asked again after a
    turned-down grasp reads its first labels back instead of making them again."""

    def __init__(self, model) -> None:
        self.model = model
        self._seen: tuple | None = None  # (view, scene, labels)

    def label(self, view, scene):
        if self._seen is not None and self._seen[0] is view and self._seen[1] is scene:
            return self._seen[2]
        labels = self.model.label(view, scene)
        self._seen = (view, scene, labels)
        return labels

    def __getattr__(self, name: str):
        return getattr(self.model, name)


def choose_planned(planner: Planner, view, scene: Scene, model, executor: Executor, rng: np.random.Generator, sim: PickSimulation,
                   memory: PileMemory, replans: int) -> Planned:
    """The planner's grasp for the pile as `view` shows it, kept off what `memory` excludes, whose motions
    `sim` can plan; a grasp whose motions fail is rejected and kept off too (`turned_down_exclusion`), and
    the planner asked again, at most `replans` times (0: the first choice, planned). The last choice is
    returned with its plan even when that failed (every grasp asked for was rejected); a planner that finds
    nothing returns a choice without a grasp."""
    rejected: list[Rejected] = []
    labelled = 0
    choosing = planning = 0.0
    model = LabelledOnce(model)  # the planner asked again sees the same pile: its full labels are made once
    while True:
        t0 = time.perf_counter()
        choice = planner.choose(view, scene, model, executor, rng, exclude=memory.exclusion(view, rejected))
        t1 = time.perf_counter()
        choosing += t1 - t0
        labelled += choice.labelled
        if choice.grasp is None:
            return Planned(choice, None, tuple(rejected), labelled, choosing, planning)
        plan = sim.plan(choice.grasp)
        planning += time.perf_counter() - t1
        if not isinstance(plan, MotionFailure) or len(rejected) >= replans:
            return Planned(choice, plan, tuple(rejected), labelled, choosing, planning)
        rejected.append(Rejected(choice.grasp, plan.reason, plan.stage, plan.detail))


@dataclass
class Attempt:
    """One attempt of a round: the view it was planned on, how many pixels were labelled (for its grasp and
    the rejected ones), the grasps the motion planner turned down before it, what happened."""

    depth: np.ndarray  # (H, W) float32, metres along the optical axis, the view the grasp was chosen in
    labelled: int
    result: PickResult
    rejected: tuple[Rejected, ...] = ()


@dataclass
class RoundResult:
    """Attempts of one round, in order, the objects the pile started with, why it ended, wall seconds by stage,
    and the grasps the motion planner turned down after the last attempt (before the planner found no grasp)."""

    attempts: list[Attempt]
    objects: int
    end: str
    seconds: dict = field(default_factory=lambda: {s: 0.0 for s in STAGES})
    rejected_at_end: tuple[Rejected, ...] = ()

    @property
    def removed(self) -> int:
        """Objects taken out of the pile by the gripper (a wrong object lifted counts; fallen-off ones do not)."""
        return sum(1 for a in self.attempts if a.result.removed_id)

    @property
    def successes(self) -> int:
        return sum(1 for a in self.attempts if a.result.success)


def declutter_round(pipeline, scene: Scene, model, executor: Executor, planner: Planner, seed: int, config: PickConfig | None = None,
                    max_attempts: int | None = None, replans: int = REPLANS) -> RoundResult:
    """Clear `scene` (a pile of `pipeline`) with `planner` on `model`'s labels, picking with `executor`.

    Parameters
    ----------
    pipeline : the `ScenePipeline` that made the scene (its camera, renderer and collision pieces).
    model : the gripper's contact model (labels the pixels the planner asks for).
    executor : the gripper in the simulation.
    planner : `biggrasp.sim.planners.Planner`.
    seed : seeds the planner's random choices.
    max_attempts : stop after this many attempts (default: twice the objects).
    replans : grasps the motion planner may turn down before each attempt (`choose_planned`).
    """
    rng = np.random.default_rng(seed)
    seconds = {s: 0.0 for s in STAGES}
    t0 = time.perf_counter()
    sim = PickSimulation(scene, pipeline.collision_parts, executor, config)
    seconds["setup"] += time.perf_counter() - t0
    objects = len(scene.document.objects)
    limit = 2 * objects if max_attempts is None else max_attempts
    attempts: list[Attempt] = []
    failures = 0
    memory = PileMemory()  # the grasps that failed, or were turned down, on the pile as it still is
    end = ATTEMPT_LIMIT
    rejected_at_end: tuple[Rejected, ...] = ()
    while len(attempts) < limit:
        now = sim.scene()
        if not now.document.objects:
            end = CLEAR
            break
        t1 = time.perf_counter()
        view = pipeline.render(now)
        seconds["rendering"] += time.perf_counter() - t1
        planned = choose_planned(planner, view, now, model, executor, rng, sim, memory, replans)
        seconds["labelling"] += planned.choosing_s  # the planner's time is almost all the labels of its pixels
        if planned.choice.grasp is None:
            seconds["planning"] += planned.planning_s
            rejected_at_end = planned.rejected
            end = NO_GRASP
            break
        grasp = planned.choice.grasp
        before = sim.object_poses()
        result = sim.pick(grasp, planned.plan)
        result.timings["planning"] += planned.planning_s
        memory = memory.after(grasp, planned.rejected, result.success, before, sim.object_poses())
        seconds["planning"] += result.timings["planning"]
        seconds["physics"] += result.timings["physics"]
        seconds["labelling"] += result.timings["gripper"]
        attempts.append(Attempt(depth=view.depth, labelled=planned.labelled, result=result, rejected=planned.rejected))
        failures = 0 if result.success else failures + 1
        if failures >= 2:
            end = TWO_FAILURES
            break
    if end == ATTEMPT_LIMIT and not sim.remaining():
        end = CLEAR
    return RoundResult(attempts=attempts, objects=objects, end=end, seconds=seconds, rejected_at_end=rejected_at_end)
