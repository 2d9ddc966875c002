"""``biggrasp compare``: several grippers on the same scenes, seed for seed, and a report of what each holds.

Registered by ``biggrasp.cli.main`` (``app.command()(compare)``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import check_device, check_output_dir, parse_grippers
from biggrasp.seeds import MAX_SEED, check_seed

out = Console()
err = Console(stderr=True)

MAX_PICTURES = 50


def compare(
    out_dir: Annotated[Path, typer.Option("--out", help="report folder: report.md, report.json, PNGs and compare.mcap")],
    grippers: Annotated[str, typer.Option("--grippers", help="comma-separated grippers to compare (see 'biggrasp plugins')")],
    scenes: Annotated[int, typer.Option("--scenes", help="number of scenes; scene i has seed --seed + i", min=1, max=10000)] = 3,
    seed: Annotated[int, typer.Option("--seed", help="seed of the first scene", min=0, max=MAX_SEED)] = 0,
    metric: Annotated[Optional[str], typer.Option("--metric", help="rank every gripper by this quality metric (default: each gripper's own quality)")] = None,
    objects: Annotated[Optional[str], typer.Option("--objects", help="default builtin; 'builtin', 'household', 'adversarial' or a folder of OBJ/STL/PLY meshes in metres")] = None,
    scenario: Annotated[Optional[str], typer.Option("--scenario", help="default s1; s1, s2 or s3 (see 'biggrasp scene --help')")] = None,
    config: Annotated[Optional[Path], typer.Option("--config", help="YAML/JSON PipelineConfig; an explicit --scenario or --objects overrides its part")] = None,
    settle: Annotated[Optional[str], typer.Option("--settle", help="default physx; none keeps the drop poses")] = None,
    pictures: Annotated[int, typer.Option("--pictures", help=f"side-by-side PNGs of the first N scenes (at most {MAX_PICTURES})", min=0, max=MAX_PICTURES)] = 3,
    device: Annotated[str, typer.Option("--device", help="Warp device: cpu or cuda")] = "cpu",
    pick: Annotated[bool, typer.Option("--pick", help="compare picking instead: every gripper x planner clears the same piles in the simulation")] = False,
    planners: Annotated[str, typer.Option("--planners", help="with --pick: comma-separated planners (random, centroid, oracle, bignet or bignet:CKPT)")] = "centroid",
    layout: Annotated[str, typer.Option("--layout", help="with --pick: isolated or stacked")] = "stacked",
    rounds: Annotated[int, typer.Option("--rounds", help="with --pick: piles per cell; round r is scene seed --seed + r", min=1, max=100000)] = 5,
    objects_per_round: Annotated[int, typer.Option("--objects-per-round", help="with --pick: objects in each pile", min=1, max=20)] = 5,
    workers: Annotated[int, typer.Option("--workers", help="with --pick: rounds run in this many worker processes", min=1, max=256)] = 1,
    replans: Annotated[int, typer.Option("--replans", help="with --pick: grasps the arm's motion planner may turn down before each attempt, the planner asked again each time (0: every chosen grasp attempted)", min=0, max=50)] = 3,
) -> None:
    """Label the same scenes with several grippers and report, per gripper and object, what holds.

    The report (``DIR/report.md``, numbers in ``DIR/report.json``) gives per gripper and object the share of its
    pixels whose grasp holds it, the quality distributions, the objects only one gripper holds, side-by-side
    maps per scene and a ranking by one metric. A gripper whose plugin fails is named, left out, and the others
    finish; the command then ends with status 2.
    """
    if pick:
        given = [name for name, value in (("--metric", metric), ("--scenario", scenario), ("--config", config), ("--settle", settle)) if value is not None]
        if given:
            from biggrasp.errors import ConfigError

            raise ConfigError(f"{', '.join(given)} do not apply with --pick (its piles are the s1 table with --objects, --layout and --objects-per-round)")
        return compare_picks(out_dir, parse_grippers(grippers), planners, objects or "builtin", layout, rounds, objects_per_round, seed, workers, device, replans)
    from biggrasp.cli.main import _pipeline_config
    from biggrasp.compare import GripperComparison, save_histogram_png, write_markdown
    from biggrasp.label_stats import holds_image
    from biggrasp.labelling import GripperError, apply_metric, label_view, make_contact_model
    from biggrasp.pictures import save_side_by_side_png
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record import Recorder

    names = parse_grippers(grippers)
    check_output_dir(out_dir, "--out")
    check_seed(seed, "--seed", count=scenes)
    check_device(device)
    cfg = _pipeline_config(scenario, objects, config, device, settle)
    registry = load_registry()
    definitions = {name: registry.gripper(name) for name in names}
    ranked_by = {name: registry.metric_for(name, metric) if metric is not None else None for name in names}  # refused before any work
    pipeline = ScenePipeline(cfg, registry)  # a bad object set is refused before anything is written
    comparison = GripperComparison(names, metric, {name: d.reports_wrench for name, d in definitions.items()})
    models = {}
    for name, definition in definitions.items():
        try:
            models[name] = make_contact_model(definition, definition.spec_model(), device)
        except GripperError as error:
            comparison.fail(name, str(error))
            err.print(f"warning: {error}; comparing the others", highlight=False, soft_wrap=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_config = {**cfg.model_dump(mode="json"), "grippers": {n: m.spec.model_dump(mode="json") for n, m in models.items()}, "metric": metric}
    drawn = []
    with Recorder(out_dir / "compare.mcap", command="compare", config=run_config, seed=seed, argv=sys.argv) as rec:
        with err.status("comparing") as status:
            for i in range(scenes):
                s = seed + i
                scene = pipeline.scene(s)
                view = pipeline.render(scene)
                labels, held, ranked, seconds = {}, {}, {}, {}
                for name, model in list(models.items()):
                    status.update(f"scene {i + 1} of {scenes}: {name}")
                    t0 = time.perf_counter()
                    try:
                        lab = label_view(definitions[name], model, view, scene)
                        rank = lab if ranked_by[name] is None else apply_metric(name, lab, ranked_by[name], view, scene)
                    except GripperError as error:
                        comparison.fail(name, f"scene seed {s}: {error}")
                        del models[name]
                        rec.log_event("gripper failed", gripper=name, seed=s, error=str(error))
                        err.print(f"warning: seed {s}: {error}; comparing the others", highlight=False, soft_wrap=True)
                        continue
                    seconds[name] = time.perf_counter() - t0
                    labels[name], ranked[name] = lab, rank.maps["quality"]
                    held[name] = holds_image(lab, view, scene)
                comparison.add_scene(s, scene.document, view.object_ids, labels, held, ranked, seconds)
                if i < pictures and labels:
                    picture = f"scene_{s:05d}.png"
                    save_side_by_side_png(view, {n: lab.replace({"quality": ranked[n]}) for n, lab in labels.items()}, out_dir / picture,
                                          title=f"seed {s}: {len(scene.document.objects)} objects; Q = {metric or 'own quality'}")
                    drawn.append(picture)
                rec.log_event("scene compared", seed=s, grippers=list(labels), seconds=seconds)
                rec.flush()
        report = comparison.report()
        save_histogram_png(report, out_dir / "quality.png")
        write_markdown(report, out_dir / "report.md", drawn, "quality.png", f"Grippers on the same clutter: {scenes} scenes from seed {seed}")
        (out_dir / "report.json").write_text(json.dumps(report, indent=1))
        rec.log_json("/compare/report", {k: v for k, v in report.items() if k != "objects"}, schema_name="biggrasp.CompareReport")
    for name in report["ranking"]:
        row = report["per_gripper"][name]
        share = "-" if row["holding_share"] is None else f"{100 * row['holding_share']:.1f} %"
        out.print(f"{name:16s} holds on {share} of object pixels, {row['objects_held']} of {row['objects']} objects; "
                  f"mean best Q per object {row['mean_best_ranked_quality'] or 0.0:.3f}", highlight=False)
    out.print(f"{out_dir}/report.md (numbers in report.json, pictures {', '.join(drawn + ['quality.png'])}); record {out_dir / 'compare.mcap'}")
    if report["failed"]:
        raise GripperError(f"{len(report['failed'])} gripper(s) failed and were left out of the report: "
                           + "; ".join(f"{g}: {why}" for g, why in report["failed"].items()))


def compare_picks(out_dir: Path, names: list[str], planners: str, objects: str, layout: str, rounds: int, per_round: int, seed: int, workers: int, device: str,
                  replans: int = 3) -> None:
    """``compare --pick``: every gripper x planner on the same piles; DIR/pick_report.md (a table like the
    paper's Tables III-IV), pick_report.json and pick_rates.png, the run record DIR/compare_pick.mcap."""
    from biggrasp.cli.pick import check_layout, rate_line, run_cell
    from biggrasp.errors import ConfigError
    from biggrasp.record import Recorder
    from biggrasp.record.picks import SUMMARY
    from biggrasp.sim.benchmark import PickBenchmarkConfig, check_benchmark

    check_output_dir(out_dir, "--out")
    check_seed(seed, "--seed", count=rounds)
    check_device(device)
    check_layout(layout)
    chosen = [p.strip() for p in planners.split(",")]
    if not chosen or any(not p for p in chosen):
        raise ConfigError(f"--planners {planners!r}: name at least one planner, separated by commas")
    cells = [PickBenchmarkConfig(gripper=g, planner=p, objects=objects, layout=layout, rounds=rounds, objects_per_round=per_round, seed=seed, device=device,
                                 replans=replans)
             for g in names for p in chosen]
    for cell in cells:
        check_benchmark(cell)  # everything refused before any work
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    with Recorder(out_dir / "compare_pick.mcap", command="compare --pick", config={"cells": [c.model_dump(mode="json") for c in cells], "workers": workers}, seed=seed, argv=sys.argv) as rec:
        with err.status("picking") as status:
            for k, cell in enumerate(cells):
                _, summary = run_cell(cell, workers, rec, status, label=f"{cell.gripper} / {cell.planner} ({k + 1} of {len(cells)}): ")
                rec.log_json(SUMMARY, {"gripper": cell.gripper, "planner": cell.planner, **summary}, schema_name="biggrasp.PickSummary")
                results.append({"gripper": cell.gripper, "planner": cell.planner, **summary})
    title = f"Picking on the same clutter: {rounds} {layout} {objects} piles of {per_round} objects from seed {seed}"
    lines = [f"# {title}", "", "| gripper | planner | attempts | grasp success (95 % CI) | declutter (95 % CI) | main failures |", "|---|---|---|---|---|---|"]
    for r in results:
        def cell_text(rate, ci) -> str:
            return "-" if rate is None else f"{100 * rate:.1f} % ({100 * ci[0]:.1f}-{100 * ci[1]:.1f})"

        failures = ", ".join(f"{n} {why}" for why, n in r["reasons"].items() if why != "success") or "none"
        lines.append(f"| {r['gripper']} | {r['planner']} | {r['attempts']} | {cell_text(r['grasp_success_rate'], r['grasp_success_ci95'])} | "
                     f"{cell_text(r['declutter_rate'], r['declutter_ci95'])} | {failures} |")
    lines += ["", "Every gripper and planner met the same piles (round r: scene seed seed + r), object for object.", "", "![rates](pick_rates.png)", ""]
    (out_dir / "pick_report.md").write_text("\n".join(lines))
    (out_dir / "pick_report.json").write_text(json.dumps({"title": title, "cells": results}, indent=1))
    save_rates_png(results, out_dir / "pick_rates.png", title)
    for r in results:
        out.print(f"{r['gripper']:16s} {r['planner']:9s} {rate_line(r)}", highlight=False)
    out.print(f"{out_dir}/pick_report.md (numbers in pick_report.json, picture pick_rates.png); record {out_dir / 'compare_pick.mcap'}", highlight=False)


def save_rates_png(results: list[dict], path: Path, title: str) -> None:
    """Grouped bars of grasp success and declutter rates per gripper x planner, with their 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = [f"{r['gripper']}\n{r['planner']}" for r in results]
    x = np.arange(len(results))
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(results)), 3.6), dpi=120)
    for offset, key, ci, name in ((-0.18, "grasp_success_rate", "grasp_success_ci95", "grasp success"), (0.18, "declutter_rate", "declutter_ci95", "declutter")):
        rate = np.array([r[key] or 0.0 for r in results])
        low = np.array([r[ci][0] for r in results])
        high = np.array([r[ci][1] for r in results])
        ax.bar(x + offset, 100 * rate, 0.36, label=name, yerr=[100 * np.maximum(rate - low, 0), 100 * np.maximum(high - rate, 0)], capsize=3)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("%")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
