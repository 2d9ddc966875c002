"""A clutter-removal round (VGN/GIGA's protocol): render the pile, plan a grasp, pick, until the pile is clear,
two attempts in a row have failed, or no grasp is found.

Wall time is added up by stage: ``rendering`` (the depth view of the simulated poses), ``labelling`` (the
planner's labels of the pixels it needs, and the gripper's evaluation at each reached pose), ``planning``
(choosing the grasp, IK, collision checks), ``physics`` (PhysX steps) and ``setup`` (building the
simulation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from biggrasp.executor import Executor
from biggrasp.scene.scene import Scene
from biggrasp.sim.pick import PickConfig, PickResult, PickSimulation
from biggrasp.sim.planners import Planner

STAGES = ("rendering", "labelling", "planning", "physics", "setup")
CLEAR, TWO_FAILURES, NO_GRASP, ATTEMPT_LIMIT = "clear", "two failures", "no grasp", "attempt limit"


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
    end = ATTEMPT_LIMIT
    while len(attempts) < limit:
        now = sim.scene()
        if not now.document.objects:
            end = CLEAR
            break
        t1 = time.perf_counter()
        view = pipeline.render(now)
        t2 = time.perf_counter()
        choice = planner.choose(view, now, model, executor, rng)
        t3 = time.perf_counter()
        seconds["rendering"] += t2 - t1
        seconds["labelling"] += t3 - t2  # the planner's time is almost all the labels of its pixels
        if choice.grasp is None:
            end = NO_GRASP
            break
        result = sim.pick(choice.grasp)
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
