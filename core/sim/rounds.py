"""A clutter-removal round (VGN/GIGA's protocol): render the pile, plan a grasp, pick, until the pile is clear,
two attempts in a row have failed, or no grasp is found.

A failed attempt often leaves the pile as it was (an unreachable pose or a colliding approach moves nothing, a
cup that does not seal hardly does), and a planner that sees the same pile chooses the same grasp again: the
round would then end on one grasp tried twice. So the grasps that failed on the pile as it still is (no object
moved more than `UNCHANGED_M` or turned more than `UNCHANGED_RAD` since they were tried) keep the planner off
their spots: no pixel of the same object whose surface point lies within `RETRY_DISTANCE_M` of a failed
grasp's point (`retry_exclusion`). Once the pile changes, they are forgotten.

Wall time is added up by stage: ``rendering`` (the depth view of the simulated poses), ``labelling`` (the
planner's labels of the pixels it needs, and the gripper's evaluation at each reached pose), ``planning``
(choosing the grasp, IK, collision checks), ``physics`` (PhysX steps) and ``setup`` (building the
simulation).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from biggrasp.executor import Executor, Grasp
from biggrasp.scene.scene import Scene
from biggrasp.sim.pick import PickConfig, PickResult, PickSimulation
from biggrasp.sim.planners import Planner

STAGES = ("rendering", "labelling", "planning", "physics", "setup")
CLEAR, TWO_FAILURES, NO_GRASP, ATTEMPT_LIMIT = "clear", "two failures", "no grasp", "attempt limit"
# A pile whose objects all moved less than this (metres, radians) during an attempt is the pile it was.
UNCHANGED_M, UNCHANGED_RAD = 0.002, math.radians(2.0)
# A grasp that failed on the pile as it still is keeps the planner this far from its point, on its object.
RETRY_DISTANCE_M = 0.01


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
    points = view.points_world()
    exclude = np.zeros(view.mask.shape, bool)
    for grasp in failed:
        near = np.linalg.norm(points - np.asarray(grasp.point, dtype=np.float64), axis=-1) <= RETRY_DISTANCE_M  # NaN (no hit): False
        exclude |= near & (view.object_ids == grasp.object_id)
    return exclude


@dataclass
class Attempt:
    """One attempt of a round: the view it was planned on, how many pixels were labelled, what happened."""

    depth: np.ndarray  # (H, W) float32, metres along the optical axis, the view the grasp was chosen in
    labelled: int
    result: PickResult


@dataclass
class RoundResult:
    """Attempts of one round, in order, the objects the pile started with, why it ended, wall seconds by stage."""

    attempts: list[Attempt]
    objects: int
    end: str
    seconds: dict = field(default_factory=lambda: {s: 0.0 for s in STAGES})

    @property
    def removed(self) -> int:
        """Objects taken out of the pile by the gripper (a wrong object lifted counts; fallen-off ones do not)."""
        return sum(1 for a in self.attempts if a.result.removed_id)

    @property
    def successes(self) -> int:
        return sum(1 for a in self.attempts if a.result.success)


def declutter_round(pipeline, scene: Scene, model, executor: Executor, planner: Planner, seed: int, config: PickConfig | None = None,
                    max_attempts: int | None = None) -> RoundResult:
    """Clear `scene` (a pile of `pipeline`) with `planner` on `model`'s labels, picking with `executor`.

    Parameters
    ----------
    pipeline : the `ScenePipeline` that made the scene (its camera, renderer and collision pieces).
    model : the gripper's contact model (labels the pixels the planner asks for).
    executor : the gripper in the simulation.
    planner : `biggrasp.sim.planners.Planner`.
    seed : seeds the planner's random choices.
    max_attempts : stop after this many attempts (default: twice the objects).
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
    failed: list[Grasp] = []  # the grasps that failed on the pile as it still is
    end = ATTEMPT_LIMIT
    while len(attempts) < limit:
        now = sim.scene()
        if not now.document.objects:
            end = CLEAR
            break
        t1 = time.perf_counter()
        view = pipeline.render(now)
        t2 = time.perf_counter()
        choice = planner.choose(view, now, model, executor, rng, exclude=retry_exclusion(view, failed))
        t3 = time.perf_counter()
        seconds["rendering"] += t2 - t1
        seconds["labelling"] += t3 - t2  # the planner's time is almost all the labels of its pixels
        if choice.grasp is None:
            end = NO_GRASP
            break
        before = sim.object_poses()
        result = sim.pick(choice.grasp)
        failed = still_failed(failed, choice.grasp, result.success, before, sim.object_poses())
        seconds["planning"] += result.timings["planning"]
        seconds["physics"] += result.timings["physics"]
        seconds["labelling"] += result.timings["gripper"]
        attempts.append(Attempt(depth=view.depth, labelled=choice.labelled, result=result))
        failures = 0 if result.success else failures + 1
        if failures >= 2:
            end = TWO_FAILURES
            break
    if end == ATTEMPT_LIMIT and not sim.remaining():
        end = CLEAR
    return RoundResult(attempts=attempts, objects=objects, end=end, seconds=seconds)
