"""``biggrasp dataset``: look into and check a generated dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import check_picture_file
from biggrasp.seeds import MAX_SEED

dataset_app = typer.Typer(add_completion=False, no_args_is_help=True, help="Inspect and verify datasets made by 'biggrasp generate'.")
out = Console()
err = Console(stderr=True)

DirArg = Annotated[Path, typer.Argument(help="dataset directory")]


@dataset_app.command("info")
def info(
    directory: DirArg,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    png: Annotated[Optional[Path], typer.Option("--png", help="grid of random samples: depth and each gripper's Q")] = None,
    samples: Annotated[int, typer.Option(help="scenes in the picture", min=1, max=64)] = 6,
    seed: Annotated[int, typer.Option(help="seed of the random choice of scenes", min=0, max=MAX_SEED)] = 0,
) -> None:
    """Counts (scenes, grasps per gripper), value histograms and disk size."""
    from biggrasp.data.info import dataset_info, save_samples_png

    check_picture_file(png, "--png")
    summary = dataset_info(directory, seed=seed)
    if png is not None and summary["finished_scenes"]:
        save_samples_png(directory, png, count=samples, seed=seed)
        summary["png"] = str(png)
    if as_json:
        print(json.dumps(summary))
        return
    out.print(f"{directory}: {summary['finished_scenes']} of {summary['scenes']} scenes finished "
              f"({summary['finished_shards']} of {summary['shards']} shards), {summary['image'][1]} x {summary['image'][0]} px")
    for name, g in summary["grippers"].items():
        out.print(f"  {name} ({g['plugin']} {g['plugin_version']}): {g['grasps']:,} grasps")
        for map_name, h in g["histograms"].items():
            lo, hi = h["range"]
            out.print(f"    {map_name:14s} [{lo:g}, {hi:g}] over {h['scenes']} scenes: {' '.join(str(c) for c in h['counts'])}")
        lift = g.get("lift")
        if lift and lift["objects"]:
            sealed = f"sealed {100 * lift['sealed_share']:.1f} %, " if lift["sealed_share"] is not None else ""
            out.print(f"    lift over {lift['scenes']} scenes: of {lift['object_pixels']:,} object pixels {sealed}holding {100 * lift['holding_share']:.1f} %; "
                      f"the best-quality pixel holds on {100 * lift['best_quality_holds_share']:.1f} % of {lift['objects']} objects")
        for map_name, share in g["shares"].items():
            out.print(f"    {map_name:14s} share of labelled pixels that are 1: " + ("-" if share is None else f"{share:.4f}"))
    for store, size in summary["bytes"].items():
        per = summary["bytes_per_scene"][store]
        out.print(f"  {store:28s} {size / 1e6:10.2f} MB" + (f"  ({per / 1e3:.1f} KB per scene)" if per else ""))
    if png is not None:
        out.print(f"  picture {png}")


@dataset_app.command("verify")
def verify(directory: DirArg) -> None:
    """Check every chunk and shard; exit status 0 only when all is well."""
    from biggrasp.data.stores import verify as verify_dataset

    problems = verify_dataset(directory)
    for problem in problems:
        err.print(problem, highlight=False, soft_wrap=True)
    if problems:
        err.print(f"[red]{len(problems)} problem(s)[/red] in {directory}")
        raise typer.Exit(1)
    out.print(f"{directory}: every shard finished, every chunk intact")
