"""``biggrasp pick``: the clutter-removal benchmark of one gripper and planner in the picking simulation.

Registered by ``biggrasp.cli.main`` (``app.command()(pick)``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import check_device, check_output_dir
from biggrasp.seeds import MAX_SEED, check_seed

out = Console()
err = Console(stderr=True)

ObjectsPickOpt = Annotated[str, typer.Option("--objects", help="builtin, household (YCB), adversarial (Dex-Net/EGAD) or a folder of OBJ/STL/PLY meshes in metres")]
LayoutOpt = Annotated[str, typer.Option("--layout", help="isolated: every object on the free table; stacked: half of them dropped on the others")]
RoundsOpt = Annotated[int, typer.Option("--rounds", help="piles to clear; round r is the pile of scene seed --seed + r", min=1, max=100000)]
PerRoundOpt = Annotated[int, typer.Option("--objects-per-round", help="objects in each pile", min=1, max=20)]
ReplansOpt = Annotated[int, typer.Option("--replans", help="grasps the arm's motion planner may turn down (unreachable, colliding approach) before each attempt, the planner asked again each time; 0 attempts every chosen grasp", min=0, max=50)]
WorkersOpt = Annotated[int, typer.Option("--workers", help="rounds run in this many worker processes", min=1, max=256)]


def check_layout(layout: str) -> str:
    from biggrasp.errors import ConfigError
    from biggrasp.sim.benchmark import LAYOUTS

    if layout not in LAYOUTS:
        raise ConfigError(f"--layout {layout!r}: choose isolated or stacked")
    return layout


def rate_line(summary: dict) -> str:
    """'GSR 80.0 % [68.1, 88.3] of 50 attempts; DR 90.0 % [...] of 40 objects' from a `summarise` result."""
    def pct(value) -> str:
        return "-" if value is None else f"{100 * value:.1f} %"

    low, high = summary["grasp_success_ci95"]
    d_low, d_high = summary["declutter_ci95"]
    return (f"grasp success {pct(summary['grasp_success_rate'])} [{100 * low:.1f}, {100 * high:.1f}] of {summary['attempts']} attempts; "
            f"declutter {pct(summary['declutter_rate'])} [{100 * d_low:.1f}, {100 * d_high:.1f}] of {summary['objects']} objects")


def run_cell(config, workers: int, recorder, status=None, label: str = "") -> tuple[list[dict], dict]:
    """Every round of `config` (in `workers` processes), each logged to `recorder` as it finishes; the round
    records (without their depth views) in round order, and their summary."""
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record.picks import ROUND, log_attempt
    from biggrasp.record.topics import log_scene
    from biggrasp.sim.benchmark import run_rounds, summarise

    registry = load_registry()
    pipeline = ScenePipeline(config.pipeline_config(), registry)
    camera = pipeline.camera()
    clock = max(time.time_ns(), recorder.last_time_ns + 1)  # after what the recorder holds (an earlier cell's simulated time)
    rounds = []
    for record in run_rounds(config, workers):
        labels = {"gripper": config.gripper, "planner": config.planner, "round": record["round"], "seed": record["seed"]}
        from biggrasp.scene.document import SceneDocument

        scene = pipeline.resolve(SceneDocument.model_validate(record["document"]))
        log_scene(recorder, scene, time_ns=clock)
        recorder.log_json(ROUND, {**labels, **{k: v for k, v in record.items() if k not in ("attempts", "document")}}, time_ns=clock, schema_name="biggrasp.PickRound")
        for k, attempt in enumerate(record["attempts"]):
            clock = log_attempt(recorder, attempt, camera, start_ns=clock + 1, labels={**labels, "attempt": k}) + 1
            attempt.pop("depth", None)
            attempt.pop("samples", None)  # recorded; pick.json keeps the stage ends (states) only
        recorder.flush()
        rounds.append(record)
        if status is not None:
            status.update(f"{label}{len(rounds)} of {config.rounds} rounds")
    rounds.sort(key=lambda r: r["round"])
    return rounds, summarise(rounds)


def pick(
    gripper: Annotated[str, typer.Option("--gripper", help="registered gripper (see 'biggrasp plugins')")],
    out_dir: Annotated[Path, typer.Option("--out", help="output folder: pick.json (rates and every attempt) and pick.mcap (the run record)")],
    planner: Annotated[str, typer.Option("--planner", help="random, centroid, oracle (the simulator's own labels), bignet (the gripper's shipped model) or bignet:CKPT (a trained checkpoint of the same gripper)")] = "centroid",
    approach: Annotated[Optional[str], typer.Option("--approach", help="bignet only: the approach axis from the network's direction map ('network') or the depth image's surface normal at the chosen pixel ('depth'; the default for heads that predict a direction and no yaw)")] = None,
    objects: ObjectsPickOpt = "builtin",
    layout: LayoutOpt = "stacked",
    rounds: RoundsOpt = 10,
    objects_per_round: PerRoundOpt = 5,
    seed: Annotated[int, typer.Option("--seed", help="scene seed of the first round", min=0, max=MAX_SEED)] = 0,
    replans: ReplansOpt = 3,
    workers: WorkersOpt = 1,
    device: Annotated[str, typer.Option("--device", help="Warp device: cpu or cuda")] = "cpu",
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON (grasp_success_rate, declutter_rate, attempts, ...)")] = False,
) -> None:
    """Clutter removal in the picking simulation: piles of N objects, cleared by the gripper with the planner's grasps.

    A round ends when the pile is clear, after two failures in a row, or when the planner finds no grasp.
    Before each attempt the arm's motions are planned: a grasp it cannot make is turned down and the
    planner asked again (--replans times at most); turned-down grasps are not attempts.
    Prints and saves the grasp success rate (successes / attempts) and the declutter rate (removed /
    objects) with 95 % Wilson intervals; every attempt is recorded to DIR/pick.mcap (depth, grasp, joint
    states, object poses, outcome and reason).
    """
    from biggrasp.record import Recorder
    from biggrasp.sim.benchmark import PickBenchmarkConfig, check_benchmark

    check_output_dir(out_dir, "--out")
    check_seed(seed, "--seed", count=rounds)
    check_device(device)
    check_layout(layout)
    from biggrasp.errors import ConfigError
    from biggrasp.render.depth_normals import APPROACHES

    if approach is not None and approach not in APPROACHES:
        raise ConfigError(f"--approach {approach!r}: choose {' or '.join(APPROACHES)}")
    config = PickBenchmarkConfig(gripper=gripper, planner=planner, approach=approach, objects=objects, layout=layout, rounds=rounds,
                                 objects_per_round=objects_per_round, seed=seed, device=device, replans=replans)
    check_benchmark(config)  # unknown gripper, planner or objects refused before anything is written
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with Recorder(out_dir / "pick.mcap", command="pick", config={**config.model_dump(mode="json"), "workers": workers}, seed=seed, argv=sys.argv) as rec:
        with err.status("picking") as status:
            records, summary = run_cell(config, workers, rec, status)
        summary["wall_s"] = time.perf_counter() - t0
        summary["workers"] = workers
        from biggrasp.record.picks import SUMMARY

        rec.log_json(SUMMARY, {"gripper": gripper, "planner": planner, **summary}, schema_name="biggrasp.PickSummary")
    (out_dir / "pick.json").write_text(json.dumps({"config": config.model_dump(mode="json"), "summary": summary, "rounds": records}, indent=1))
    if as_json:
        out.print_json(json.dumps({"gripper": gripper, "planner": planner, **summary}))
        return
    out.print(f"{gripper} / {planner} on {rounds} {layout} {objects} piles of {objects_per_round}: {rate_line(summary)}", highlight=False)
    reasons = ", ".join(f"{n} {r}" for r, n in summary["reasons"].items())
    out.print(f"outcomes: {reasons}; {summary['picks_per_minute'] or 0:.1f} picks per minute per worker", highlight=False)
    if summary["rejected"]:
        out.print("turned down by the motion planner before an attempt: " + ", ".join(f"{n} {r}" for r, n in summary["rejected"].items()), highlight=False)
    out.print(f"{out_dir}/pick.json, record {out_dir / 'pick.mcap'}", highlight=False)
