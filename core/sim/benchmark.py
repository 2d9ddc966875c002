"""The clutter-removal benchmark: rounds of one gripper and planner on seeded piles, in worker processes.

Round r is the pile of scene seed ``seed + r`` (N objects, ``isolated``: all on the free table, or
``stacked``: half of them dropped on the others, then settled by PhysX), so every gripper and planner meets
the same piles, object for object. A round runs in a worker process and returns JSON-ready attempt records
(with the depth view each grasp was chosen in) that the caller writes down. The rates:

- grasp success rate = successes / attempts,
- declutter rate = objects removed by the gripper / objects of the piles,

each with its 95 % Wilson score interval.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Literal

from pydantic import Field

from biggrasp.config import Config
from biggrasp.errors import ConfigError

LAYOUTS = ("isolated", "stacked")
Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial proportion; (0, 1) for no trials."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


class PickBenchmarkConfig(Config):
    """One benchmark cell: a gripper and a planner on R seeded piles."""

    gripper: str = Field(..., description="registered gripper")
    planner: str = Field("centroid", description="random, centroid, oracle or bignet:CKPT")
    approach: Literal["network", "depth"] | None = Field(None, description="bignet only: the approach axis from the network's direction map or the depth image's surface normal (None: the planner's default)")
    objects: str = Field("builtin", description="builtin, household, adversarial or a folder of meshes")
    layout: Literal["isolated", "stacked"] = Field("stacked", description="isolated: every object on the free table; stacked: half dropped on the others")
    rounds: int = Field(10, ge=1, le=100000, description="piles; round r is scene seed seed + r")
    objects_per_round: int = Field(5, ge=1, le=20, description="objects in each pile (the s1 table holds up to 20)")
    seed: int = Field(0, ge=0, description="scene seed of the first round (the planner's seed too)")
    max_attempts: int | None = Field(None, ge=1, le=1000, description="attempts per round at most (default: twice the objects)")
    device: str = Field("cpu", description="Warp device of rendering and labels")
    spec: dict = Field(default_factory=dict, description="gripper spec overrides (SI units)")
    replans: int = Field(3, ge=0, le=50, description="grasps the arm's motion planner may turn down (unreachable, colliding approach) before each attempt, the planner asked again each time (0: every chosen grasp is attempted)")
    sample_s: float | None = Field(0.2, gt=0.0, le=10.0, description="the arm and the pile are sampled this often per attempt for the record, simulated seconds (`PickConfig.sample_s`; None: stage ends only)")
    settle_after_s: float = Field(5.0, ge=0.0, le=10.0, description="after an attempt the pile is simulated until it is at rest, at most this long, seconds (`PickConfig.settle_after_s`)")

    def pipeline_config(self):
        """The scene pipeline of the piles: scenario s1's table and camera, N objects, the layout's stacking."""
        from biggrasp.pipeline import objects_config

        return pile_pipeline_config(objects_config(self.objects).model_dump(mode="json"), self.layout, self.objects_per_round, self.device)


def check_benchmark(config: PickBenchmarkConfig):
    """Refuse what cannot run before any work (unknown gripper, no executor, bad planner or objects); the
    registry, the gripper definition and its spec."""
    from biggrasp.plugin_manager import load_registry
    from biggrasp.sim.planners import make_planner

    registry = load_registry()
    make_planner(config.planner, config.gripper, registry, config.approach)
    definition = registry.gripper(config.gripper)
    if definition.executor is None:
        raise ConfigError(f"gripper {config.gripper!r} has no executor for the picking simulation")
    spec = definition.spec_model.parse(config.spec)
    from biggrasp.pipeline import ScenePipeline

    ScenePipeline(config.pipeline_config(), registry)  # an empty or broken object set is refused here
    return registry, definition, spec


def make_executor(definition, spec):
    """The gripper's executor for `spec`, checked against the `biggrasp.executor.Executor` protocol."""
    from biggrasp.executor import executor_problems
    from biggrasp.labelling import GripperError

    if definition.executor is None:
        raise ConfigError(f"gripper {definition.name!r} has no executor for the picking simulation")
    try:
        executor = definition.executor(spec)
    except Exception as error:  # noqa: BLE001 - a plugin's failure is reported by name, not as a crash
        raise GripperError(f"gripper {definition.name!r}: its executor factory failed: {type(error).__name__}: {error}") from error
    problems = executor_problems(executor)
    if problems:
        raise GripperError(f"gripper {definition.name!r}: its executor {type(executor).__name__} does not satisfy biggrasp.executor.Executor: {'; '.join(problems)}")
    return executor


def run_round(config: PickBenchmarkConfig, index: int) -> dict:
    """Round `index` of `config` in this process: a JSON-ready record (attempts with their depth views as
    float32 arrays under ``depth`` and their pose samples, with arrays, under ``samples``)."""
    from biggrasp.labelling import make_contact_model
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.sim.pick import PickConfig
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import declutter_round

    t0 = time.perf_counter()
    registry, definition, spec = check_benchmark(config)
    pipeline = ScenePipeline(config.pipeline_config(), registry)
    seed = config.seed + index
    scene = pipeline.scene(seed)
    scene_s = time.perf_counter() - t0
    model = make_contact_model(definition, spec, config.device)
    executor = make_executor(definition, spec)
    result = declutter_round(pipeline, scene, model, executor, make_planner(config.planner, config.gripper, registry, config.approach), seed,
                             PickConfig(sample_s=config.sample_s, settle_after_s=config.settle_after_s), max_attempts=config.max_attempts, replans=config.replans)
    from biggrasp.sim.pick import _json_ready

    attempts = [{"labelled": a.labelled, "depth": a.depth, "samples": a.result.samples,
                 **_json_ready({**a.result.summary(), "states": a.result.states, "rejected": [r.summary() for r in a.rejected]})}
                for a in result.attempts]
    return {
        "round": index,
        "seed": seed,
        "objects": result.objects,
        "names": [o.name for o in scene.document.objects],
        "end": result.end,
        "successes": result.successes,
        "removed": result.removed,
        "attempts": attempts,
        "rejected_at_end": _json_ready([r.summary() for r in result.rejected_at_end]),
        "seconds": {**result.seconds, "scene": scene_s, "total": time.perf_counter() - t0},
        "document": scene.document.model_dump(mode="json"),
    }


def _worker_round(payload: tuple[dict, int]) -> dict:
    config, index = payload
    return run_round(PickBenchmarkConfig.parse(config), index)


def run_rounds(config: PickBenchmarkConfig, workers: int = 1) -> Iterator[dict]:
    """Every round's record, as rounds finish (in worker processes when `workers` > 1)."""
    if workers <= 1:
        for index in range(config.rounds):
            yield run_round(config, index)
        return
    context = multiprocessing.get_context("spawn")  # Warp and PhysX are not fork-safe
    payload = config.model_dump(mode="json")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(_worker_round, (payload, index)) for index in range(config.rounds)]
        for future in as_completed(futures):
            yield future.result()


def summarise(rounds: list[dict]) -> dict:
    """Rates and their 95 % Wilson intervals, outcome counts and time shares over `rounds` records."""
    attempts = sum(len(r["attempts"]) for r in rounds)
    successes = sum(r["successes"] for r in rounds)
    removed = sum(r["removed"] for r in rounds)
    objects = sum(r["objects"] for r in rounds)
    reasons: dict[str, int] = {}
    for r in rounds:
        for a in r["attempts"]:
            reasons[a["reason"]] = reasons.get(a["reason"], 0) + 1
    rejected: dict[str, int] = {}  # grasps the motion planner turned down before an attempt, by reason
    for r in rounds:
        for a in [*r["attempts"], {"rejected": r.get("rejected_at_end")}]:
            for turned_down in a.get("rejected") or ():
                rejected[turned_down["reason"]] = rejected.get(turned_down["reason"], 0) + 1
    ends: dict[str, int] = {}
    for r in rounds:
        ends[r["end"]] = ends.get(r["end"], 0) + 1
    stages = ("rendering", "labelling", "planning", "physics", "setup")
    seconds = {s: sum(r["seconds"][s] for r in rounds) for s in stages}
    wall = sum(r["seconds"]["total"] - r["seconds"]["scene"] for r in rounds)
    return {
        "rounds": len(rounds),
        "attempts": attempts,
        "successes": successes,
        "grasp_success_rate": successes / attempts if attempts else None,
        "grasp_success_ci95": list(wilson_interval(successes, attempts)),
        "objects": objects,
        "removed": removed,
        "declutter_rate": removed / objects if objects else None,
        "declutter_ci95": list(wilson_interval(removed, objects)),
        "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "rejected": dict(sorted(rejected.items(), key=lambda kv: -kv[1])),
        "round_ends": ends,
        "pick_seconds": wall,
        "picks_per_minute": 60.0 * attempts / wall if wall > 0 else None,
        "time_shares": {s: (seconds[s] / wall if wall > 0 else None) for s in stages},
    }


def pile_pipeline_config(objects: dict, layout: str, per_round: int, device: str = "cpu"):
    """The scene pipeline of picking piles from an object-set config (JSON data): scenario s1's table and
    camera (the arm reaches all of it), `per_round` objects, the layout's stacking."""
    from biggrasp.pipeline import PipelineConfig

    base = PipelineConfig.for_scenario("s1").model_dump(mode="json")
    base["objects"] = dict(objects)
    base["clutter"].update({"min_objects": per_round, "max_objects": per_round, "first_layer_fraction": 1.0 if layout == "isolated" else 0.5})
    base["device"] = device
    return PipelineConfig.parse(base)


def same_clutter(pipeline, scenes: list, grippers: list[str], planners: list[str], seed: int, registry, device: str = "cpu") -> list[dict]:
    """Every gripper x planner clearing the same `scenes` (piles of `pipeline`), in this process: one
    `summarise` row per cell, with ``gripper``, ``planner`` and ``wall_s``. Grippers without an executor
    are left out. Round k's planner seed is ``seed + k``, as in the benchmark."""
    from biggrasp.labelling import make_contact_model
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import declutter_round

    rows = []
    for name in grippers:
        definition = registry.gripper(name)
        if definition.executor is None:
            continue
        spec = definition.spec_model.parse({})
        model = make_contact_model(definition, spec, device)
        for planner_name in planners:
            t0 = time.perf_counter()
            planner = make_planner(planner_name, name, registry)
            records = []
            for k, scene in enumerate(scenes):
                t1 = time.perf_counter()
                result = declutter_round(pipeline, scene, model, make_executor(definition, spec), planner, seed + k)
                records.append({"objects": result.objects, "successes": result.successes, "removed": result.removed, "end": result.end,
                                "attempts": [{"reason": a.result.reason, "rejected": [r.summary() for r in a.rejected]} for a in result.attempts],
                                "rejected_at_end": [r.summary() for r in result.rejected_at_end],
                                "seconds": {**result.seconds, "scene": 0.0, "total": time.perf_counter() - t1}})
            rows.append({"gripper": name, "planner": planner_name, **summarise(records), "wall_s": time.perf_counter() - t0})
    return rows
