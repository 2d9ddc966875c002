"""Re-run the recorded attempts of a ``pick`` or ``compare --pick`` record from the record alone and compare.

For every recorded round (`biggrasp.record.pick_replay.pick_rounds`): the benchmark cell is rebuilt from the
run's recorded config (gripper, spec, planner, objects, layout, device, pose sampling), the pile from its
recorded ``/scene/document`` (and generated again from the config and the round's seed, to compare), and the
arm, the gripper and the planner (seeded with the round's seed, as the run seeded it) are set up as the run set
them up. Then, attempt by attempt, in the recorded order on one simulated world:

1. the view of the pile as it is now is rendered again and compared with the recorded depth (the planner's
   input);
2. the planner chooses again, the arm's motions checked as the run checked them, and its grasp, the grasps
   the motion planner turned down before it and the labelled pixel count are compared with the recorded ones;
3. the recorded grasp is attempted, and the outcome (success), the reason, the lifted object, the rest of
   the outcome's numbers (detail, grip, reached pose, lift, simulated time, objects fallen off; not the wall
   timings), the arm and every object at each stage end and at every pose sample are compared with the
   recorded ones.

After the last recorded attempt, the round's rules (two failures in a row, the pile clear, the attempt limit,
or the planner finding no grasp) must end the round as it was recorded to end.

Poses recorded on ``/pick/tf`` are compared after the same conversion to a transform message and back, so
every comparison is bit for bit; on the same machine and package versions they must all be identical. A
recorded grasp that cannot be attempted (tampered with, or from a version that wrote it otherwise) is reported
as a difference, and the rest of its round as not re-run, since the pile after it is unknown.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from biggrasp.errors import BigGraspError, RecordError
from biggrasp.record.pick_replay import PickAttempt, PickRound, pick_rounds
from biggrasp.record.replay import Replay, RunSummary

if TYPE_CHECKING:
    from biggrasp.sim.benchmark import PickBenchmarkConfig
from biggrasp.record.resimulate import Comparison, StepCheck, compare_arrays, compare_json

__all__ = ["OUTCOME_FIELDS", "PICK_COMMANDS", "resimulate_picks"]

PICK_COMMANDS = ("pick", "compare --pick")
"""Commands whose records hold pick attempts."""
OUTCOME_FIELDS = ("object_id", "detail", "force_limit_n", "weight_n", "tcp_error_m", "max_tracking_error_rad", "lifted_m", "sim_time_s",
                  "fell_off", "grip", "reached_tcp_T")
"""Fields of ``/pick/attempt`` compared as "outcome details" (besides success, reason and the lifted object)."""


def cell_config(summary: RunSummary, pile: PickRound) -> PickBenchmarkConfig:
    """The `PickBenchmarkConfig` of a recorded round: the run's config (``pick``) or the cell of its gripper and
    planner (``compare --pick``)."""
    from biggrasp.sim.benchmark import PickBenchmarkConfig

    config = summary.config
    if summary.command == "pick":
        data: Mapping[str, Any] | None = config
    else:
        data = next((c for c in config.get("cells") or [] if c.get("gripper") == pile.gripper and c.get("planner") == pile.planner), None)
        if data is None:
            raise RecordError(f"{summary.path}: the recorded config has no cell of {pile.gripper} / {pile.planner}")
    fields = {k: v for k, v in data.items() if k in PickBenchmarkConfig.model_fields}
    fields.setdefault("sample_s", None)  # records from before pose samples: the run took none
    fields.setdefault("replans", 0)  # records from before motion-checked choices: every chosen grasp was attempted
    return PickBenchmarkConfig.parse(fields)


def _roundtrip(T: Any) -> np.ndarray:
    """A (4, 4) pose as it reads back from a ``/pick/tf`` transform."""
    from biggrasp.record.foxglove import frame_transforms, transform_to_matrix

    return transform_to_matrix(frame_transforms([("world", "x", np.asarray(T, dtype=np.float64))], time_ns=0).transforms[0])


def _poses(name: str, recorded: list, computed: list[dict]) -> Comparison:
    """The arm's joint angles and every object's pose at each stage end, recorded against re-computed."""
    if len(recorded) != len(computed):
        return Comparison(name, False, f"{len(computed)} stage ends, recorded {len(recorded)}")
    for mine, theirs in zip(computed, recorded):
        if mine["stage"] != theirs.stage:
            return Comparison(name, False, f"stage {mine['stage']!r}, recorded {theirs.stage!r}")
        objects = {int(k): T for k, T in mine["objects"].items()}
        ids = sorted(objects)
        if ids != sorted(theirs.objects):
            return Comparison(name, False, f"at {mine['stage']}: objects {ids}, recorded {sorted(theirs.objects)}")
        q = compare_arrays("q", theirs.q, np.asarray(mine["q"], dtype=np.float64))
        if not q.identical:
            return Comparison(name, False, f"joint angles at {mine['stage']}: {q.detail}")
        for oid in ids:
            pose = compare_arrays("pose", theirs.objects[oid], _roundtrip(objects[oid]))
            if not pose.identical:
                return Comparison(name, False, f"object {oid} at {mine['stage']}: {pose.detail}")
    return Comparison(name, True)


class _Cell:
    """What re-running the rounds of one gripper and planner needs, built once."""

    def __init__(self, config, registry) -> None:
        from biggrasp.pipeline import ScenePipeline
        from biggrasp.sim.benchmark import check_benchmark

        self.config = config
        _, self.definition, self.spec = check_benchmark(config)
        self.pipeline = ScenePipeline(config.pipeline_config(), registry)


def _recorded_grasp(data: Any):
    from biggrasp.executor import Grasp

    if not isinstance(data, dict):
        raise ValueError("no grasp recorded")
    closing = data.get("closing_axis")
    pixel = data.get("pixel")
    quality = data.get("quality")
    return Grasp(point=np.asarray(data["point_m"], dtype=np.float64), approach=np.asarray(data["approach"], dtype=np.float64),
                 depth_m=float(data["depth_m"]), object_id=int(data["object_id"]), pixel=None if pixel is None else (int(pixel[0]), int(pixel[1])),
                 quality=float("nan") if quality is None else float(quality), closing_axis=None if closing is None else np.asarray(closing, dtype=np.float64))


def _rerun_round(pile: PickRound, cell: _Cell, checks: list[StepCheck]) -> None:
    from pydantic import ValidationError

    from biggrasp.labelling import make_contact_model
    from biggrasp.scene.document import SceneDocument
    from biggrasp.sim.benchmark import make_executor
    from biggrasp.sim.pick import PickConfig, PickSimulation, _json_ready
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import PileMemory, choose_planned

    config = cell.config
    label = f"{pile.gripper} / {pile.planner} round {pile.round} (seed {pile.seed})"
    check = StepCheck(len(checks), f"{label}: pile")
    checks.append(check)

    def skip(why: str, attempts: list[PickAttempt]) -> None:
        for attempt in attempts:
            checks.append(StepCheck(len(checks), f"{label} attempt {attempt.attempt}", [Comparison("attempt", False, f"not re-run: {why}")]))

    if pile.document is None or pile.seed is None:
        check.comparisons.append(Comparison("pile", False, "the record holds no /scene/document (or seed) for this round"))
        return skip("the pile is not recorded", pile.attempts)
    try:
        document = SceneDocument.model_validate(pile.document)
    except ValidationError as err:
        check.comparisons.append(Comparison("pile", False, f"the recorded /scene/document is not valid: {err.error_count()} errors"))
        return skip("the recorded pile is not valid", pile.attempts)
    regenerated = cell.pipeline.scene(int(pile.seed)).document.model_dump(mode="json")
    check.comparisons.append(compare_json("pile from config and seed", pile.document, regenerated))
    try:
        scene = cell.pipeline.resolve(document)
    except BigGraspError as err:
        check.comparisons.append(Comparison("pile", False, f"the recorded pile cannot be rebuilt here: {err}"))
        return skip("the pile cannot be rebuilt", pile.attempts)
    model = make_contact_model(cell.definition, cell.spec, config.device)
    executor = make_executor(cell.definition, cell.spec)
    planner = make_planner(config.planner, config.gripper)
    rng = np.random.default_rng(int(pile.seed))  # as `declutter_round` seeds it
    sim = PickSimulation(scene, cell.pipeline.collision_parts, executor, PickConfig(sample_s=config.sample_s))
    pile_check = check
    successes: list[bool] = []
    memory = PileMemory()  # as `declutter_round` keeps it: the grasps that failed or were turned down on the pile as it still is
    for k, attempt in enumerate(pile.attempts):
        outcome = attempt.outcome or {}
        check = StepCheck(len(checks), f"{label} attempt {attempt.attempt}")
        checks.append(check)
        now = sim.scene()
        view = cell.pipeline.render(now)
        if attempt.depth is not None:
            check.comparisons.append(compare_arrays("planner's view (depth)", attempt.depth, view.depth))
        planned = choose_planned(planner, view, now, model, executor, rng, sim, memory, config.replans)
        chosen = None if planned.choice.grasp is None else planned.choice.grasp.summary()
        check.comparisons.append(compare_json("planner's grasp", outcome.get("grasp"), chosen))
        check.comparisons.append(compare_json("labelled pixels", outcome.get("labelled"), planned.labelled))
        check.comparisons.append(compare_json("grasps turned down by the motion planner", outcome.get("rejected") or [], _json_ready([r.summary() for r in planned.rejected])))
        try:
            grasp = _recorded_grasp(outcome.get("grasp"))
        except (KeyError, TypeError, ValueError, IndexError) as err:
            check.comparisons.append(Comparison("attempt", False, f"the recorded grasp cannot be attempted ({type(err).__name__}: {err})"))
            return skip(f"attempt {attempt.attempt} before it could not be re-run", pile.attempts[k + 1 :])
        before = sim.object_poses()
        result = sim.pick(grasp)
        memory = memory.after(grasp, planned.rejected, result.success, before, sim.object_poses())
        successes.append(result.success)
        computed = _json_ready(result.summary())
        check.comparisons.append(compare_json("outcome (success)", outcome.get("success"), computed["success"]))
        check.comparisons.append(compare_json("reason", outcome.get("reason"), computed["reason"]))
        check.comparisons.append(compare_json("lifted object", outcome.get("removed_id"), computed["removed_id"]))
        check.comparisons.append(compare_json("outcome details", {f: outcome.get(f) for f in OUTCOME_FIELDS}, {f: computed.get(f) for f in OUTCOME_FIELDS}))
        check.comparisons.append(_poses("arm and objects at stage ends", attempt.states, _json_ready(result.states)))
        if attempt.samples:
            check.comparisons.append(_samples(attempt, result.samples))
    limit = 2 * len(document.objects) if config.max_attempts is None else config.max_attempts
    end, rejected = _round_end(successes, limit, sim, cell.pipeline, planner, model, executor, rng, memory, config.replans)
    pile_check.comparisons.append(compare_json("how the round ended", pile.data.get("end"), end))
    pile_check.comparisons.append(compare_json("grasps turned down at the round's end", pile.data.get("rejected_at_end") or [], _json_ready(rejected)))


def _round_end(successes: list[bool], limit: int, sim, pipeline, planner, model, executor, rng, memory, replans: int) -> tuple[str, list[dict]]:
    """Why `declutter_round` would end the round after these attempts (its rules, in its order; "another
    attempt" when it would go on) and the grasps the motion planner turned down before the planner found
    none (summaries; none unless the round ends there)."""
    from biggrasp.sim.rounds import ATTEMPT_LIMIT, CLEAR, NO_GRASP, TWO_FAILURES, choose_planned

    if len(successes) >= 2 and not successes[-1] and not successes[-2]:
        return TWO_FAILURES, []
    if not sim.remaining():
        return CLEAR, []
    if len(successes) >= limit:
        return ATTEMPT_LIMIT, []
    now = sim.scene()
    view = pipeline.render(now)
    planned = choose_planned(planner, view, now, model, executor, rng, sim, memory, replans)
    if planned.choice.grasp is None:
        return NO_GRASP, [r.summary() for r in planned.rejected]
    return "another attempt", []


def _samples(attempt: PickAttempt, computed: list[dict]) -> Comparison:
    """The recorded pose samples (times, joint angles, robot links, objects) against re-computed ones, the
    poses through the same transform message as the record's."""
    from biggrasp.record.foxglove import pose_transforms, transform_to_matrix

    name = "pose samples"
    if len(computed) != len(attempt.samples):
        return Comparison(name, False, f"{len(computed)} samples, recorded {len(attempt.samples)}")
    for k, (mine, theirs) in enumerate(zip(computed, attempt.samples)):
        if mine["time_s"] != theirs.time_s or not compare_arrays("q", theirs.q, np.asarray(mine["q"], dtype=np.float64)).identical:
            return Comparison(name, False, f"sample {k} (t = {theirs.time_s} s): time or joint angles differ")
        children = list(mine["link_names"]) + [f"object_{oid}" for oid in mine["object_ids"]]
        poses = np.concatenate([np.asarray(mine["links"]).reshape(-1, 7), np.asarray(mine["objects"]).reshape(-1, 7)])
        frames = {t.child_frame_id: transform_to_matrix(t) for t in pose_transforms("world", children, poses, time_ns=0).transforms}
        recorded = {**theirs.links, **{f"object_{oid}": T for oid, T in theirs.objects.items()}}
        if sorted(frames) != sorted(recorded):
            return Comparison(name, False, f"sample {k}: frames {sorted(frames)}, recorded {sorted(recorded)}")
        for frame, T in frames.items():
            if not compare_arrays(frame, recorded[frame], T).identical:
                return Comparison(name, False, f"sample {k} (t = {theirs.time_s} s): {frame} differs")
    return Comparison(name, True)


def resimulate_picks(replay: Replay, registry: Any = None) -> list[StepCheck]:
    """Re-run every recorded round and attempt of a pick record and compare (see the module's text).

    Returns one `StepCheck` per round (its pile) and one per attempt, in record order; ``step`` numbers them.

    Raises
    ------
    RecordError
        The record is not of a pick command, or holds no complete attempt.
    """
    from biggrasp.plugin_manager import load_registry

    summary = replay.summary
    if summary.command not in PICK_COMMANDS:
        raise RecordError(f"{replay.path}: a {summary.command or 'record without run info'} record, not one of {', '.join(PICK_COMMANDS)}")
    registry = registry or load_registry()
    cells: dict[tuple[str, str], _Cell] = {}
    checks: list[StepCheck] = []
    for pile in pick_rounds(replay):
        key = (pile.gripper, pile.planner)
        if key not in cells:
            try:
                cells[key] = _Cell(cell_config(summary, pile), registry)
            except BigGraspError as err:
                checks.append(StepCheck(len(checks), f"{pile.gripper} / {pile.planner} round {pile.round}", [Comparison("pile", False, f"cannot be re-run here: {err}")]))
                continue
        _rerun_round(pile, cells[key], checks)
    if not checks:
        raise RecordError(f"{replay.path}: the record holds no recorded round to re-run")
    return checks
