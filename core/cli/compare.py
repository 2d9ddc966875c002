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
) -> None:
    """Label the same scenes with several grippers and report, per gripper and object, what holds.

    The report (``DIR/report.md``, numbers in ``DIR/report.json``) gives per gripper and object the share of its
    pixels whose grasp holds it, the quality distributions, the objects only one gripper holds, side-by-side
    maps per scene and a ranking by one metric. A gripper whose plugin fails is named, left out, and the others
    finish; the command then ends with status 2.
    """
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
