"""Dataset generation end to end: scenes/s, the time of each stage and bytes per scene on disk.

    python benchmarks/bench_generate.py [--scenes 128] [--workers 2] [--shard-size 16] [--device cpu]
                                        [--objects 20] [--settle both|physx|none] [--grippers chameleon_dhef]
                                        [--out DIR] [--keep] [--baseline-python PY [--pairs 2]]

Runs the user's command, ``python -m biggrasp.cli generate --config C --out DIR --scenes N --workers W
--grippers G``,
in a fresh process, on 240 x 240 s1 scenes whose config asks for exactly `--objects` built-in objects
(s1 asks for 10 to 20; the issue's benchmark is 20), once with settling (PhysX, the default) and once
without (``--settle none``) unless `--settle` names one. Settling always runs on the CPU workers. For each
run it prints:
  - end to end: wall time of the whole command (start-up, planning, every shard, the MCAP record) and
    scenes/s from it; also scenes/s after each worker's first shard (its caches and kernels warm);
  - how long the command ran before the record's first message (start-up, planning) and after the last shard;
  - per scene and worker, the seconds of each stage, from the shard timings the run recorded (``scene``
    is drop and settle; ``settle`` is its part): wall time, and the worker's CPU time with each stage's share
    of it (on a shared machine wall time also counts waits for a core; CPU time is the work itself); and the
    settle stage's share of the shard time;
  - bytes per scene of the stores (``biggrasp dataset info``) and the projection to the paper's 420 K scenes.
Object footprints are cached in ``$BIGGRASP_CACHE_DIR`` (default ``~/.cache/biggrasp``) like stable
poses; `--cold-cache` points it at an empty folder to include building them.

``--baseline-python PY`` times another version side by side: PY is a Python whose ``biggrasp`` is that version
(e.g. a copy of this venv with ``pip install --no-deps -e`` of a checkout of the old commit). Each settle mode then
runs the old and this version in turn, `--pairs` times (old, new, old, new, ...: both see the same load), and a
last table prints each run's scenes/s end to end, its CPU seconds per scene and worker, and this version's ratios
to the old one (the medians' ratios). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAPER_SCENES = 420_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=128)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=16)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--objects", type=int, default=20, help="objects asked for per scene (min = max)")
    parser.add_argument("--out", type=Path, default=None, help="dataset folder (default: a new temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the dataset folder")
    parser.add_argument("--cold-cache", action="store_true", help="start from an empty stable-pose and footprint cache")
    parser.add_argument("--settle", choices=("both", "physx", "none"), default="both", help="settle the piles (physx), not (none), or run both")
    parser.add_argument("--grippers", default="chameleon_dhef", help="comma-separated grippers that label every scene")
    parser.add_argument("--baseline-python", default=None, help="a Python whose biggrasp is the version to compare with, run alternately")
    parser.add_argument("--pairs", type=int, default=2, help="with --baseline-python: (old, new) runs per settle mode")
    args = parser.parse_args()
    modes = ("physx", "none") if args.settle == "both" else (args.settle,)
    if args.baseline_python:
        compare(args, modes)
        return
    rates = {}
    for mode in modes:
        print(f"\n=== --settle {mode} ===")
        rates[mode] = run(args, mode)["rate"]
    if len(rates) == 2:
        print(f"\nend to end: {rates['physx']:.2f} scenes/s with settling, {rates['none']:.2f} without "
              f"({rates['physx'] / rates['none']:.2f}x)")


def compare(args, modes) -> None:
    """Old (`--baseline-python`) and this version in turn, `--pairs` times per settle mode; a table of both."""
    import statistics

    rows = []
    for mode in modes:
        for pair in range(args.pairs):
            for version, python in (("old", args.baseline_python), ("new", sys.executable)):
                print(f"\n=== --settle {mode}, {version} version ({python}), pair {pair + 1} of {args.pairs} ===")
                rows.append({"mode": mode, "version": version, **run(args, mode, python)})
    print(f"\nside by side (old: {args.baseline_python}; new: {sys.executable}); {args.scenes} scenes, {args.workers} workers:")
    print(f"  {'settle':<7} {'version':<8} {'scenes/s end to end':>20} {'CPU s per scene and worker':>27} {'of it settle':>13} {'load before':>12}")
    for r in rows:
        print(f"  {r['mode']:<7} {r['version']:<8} {r['rate']:20.2f} {r['cpu_per_scene']:27.3f} {r['settle_cpu_per_scene']:13.3f} {r['load']:12.2f}")
    for mode in modes:
        def median(version, key):
            return statistics.median(r[key] for r in rows if r["mode"] == mode and r["version"] == version)
        print(f"  --settle {mode}: new/old scenes/s end to end {median('new', 'rate') / median('old', 'rate'):.2f}x "
              f"({median('old', 'rate'):.2f} -> {median('new', 'rate'):.2f}, medians); CPU per scene "
              f"{median('old', 'cpu_per_scene'):.3f} -> {median('new', 'cpu_per_scene'):.3f} s "
              f"({median('new', 'cpu_per_scene') / median('old', 'cpu_per_scene'):.2f}x)")


def run(args, settle: str, python: str | None = None) -> dict[str, float]:
    """One generate run with `settle` by `python` (default: this one); prints its figures and returns its end-to-end
    scenes/s (``rate``), CPU seconds per scene and worker (all stages, and settling) and the 1-minute load average
    before it."""
    from biggrasp.data import DatasetReader
    from biggrasp.data.info import dataset_info
    from biggrasp.pipeline import PipelineConfig
    from biggrasp.record import RunRecord

    work = Path(tempfile.mkdtemp(prefix="bench_generate_"))
    out = (args.out / settle if args.out else work / "dataset")
    # only what differs from the defaults, so that an older version (--baseline-python) reads it with its own defaults
    config = PipelineConfig.for_scenario("s1").model_dump(mode="json", exclude_defaults=True)
    config.setdefault("clutter", {}).update(min_objects=args.objects, max_objects=args.objects)
    config_path = work / "pipeline.json"
    config_path.write_text(json.dumps(config))
    env = dict(os.environ)
    if args.cold_cache:
        env["BIGGRASP_CACHE_DIR"] = str(work / "cache")
    command = [
        python or sys.executable, "-m", "biggrasp.cli", "generate", "--config", str(config_path), "--out", str(out),
        "--scenes", str(args.scenes), "--workers", str(args.workers), "--shard-size", str(args.shard_size), "--device", args.device,
        "--settle", settle, "--grippers", args.grippers,
    ]
    print("command:", " ".join(command[1:]))
    load = os.getloadavg()[0]
    started_ns = time.time_ns()
    t0 = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    ended_ns = time.time_ns()
    if done.returncode != 0:
        sys.exit(f"generate failed ({done.returncode}):\n{done.stderr[-3000:]}")
    print(done.stdout.strip())

    (record_path,) = sorted(out.glob("generate-*.mcap"))
    messages = list(RunRecord(record_path).messages())
    shard_messages = [m for m in messages if m.topic == "/generate/shard"]
    shards = sorted((m.data for m in shard_messages), key=lambda s: s["shard"])
    info = dataset_info(out, histogram_scenes=0)
    scenes = sum(s["scenes"][1] - s["scenes"][0] for s in shards)
    grippers = sorted(shards[0]["label_s"])
    # A worker's first shard carries its set-up (imports, registry, kernels, object caches): warm shards have none.
    warm = [s for s in shards if s["setup_s"] == 0.0]
    first_ns, last_shard_ns = min(m.log_time_ns for m in messages), max(m.log_time_ns for m in shard_messages)
    span = (last_shard_ns - first_ns) / 1e9

    print(f"\nmachine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, device {args.device}, "
          f"{args.workers} workers, {args.scenes} scenes of {args.objects} objects asked, shards of {args.shard_size}")
    print(f"end to end (whole command, {wall:.1f} s): {scenes / wall:.2f} scenes/s")
    print(f"from the record's start to its last shard ({span:.1f} s): {scenes / span:.2f} scenes/s")
    print(f"  before the record's start (start-up, planning): {(first_ns - started_ns) / 1e9:.1f} s; "
          f"after the last shard (first-scene pictures, sizes, exit): {(ended_ns - last_shard_ns) / 1e9:.1f} s")
    if warm:
        per_scene_warm = sum(s["seconds"] for s in warm) / sum(s["scenes"][1] - s["scenes"][0] for s in warm)
        print(f"warm shards ({len(warm)} of {len(shards)}): {per_scene_warm:.3f} s per scene and worker "
              f"-> {args.workers / per_scene_warm:.2f} scenes/s with {args.workers} workers busy")
    print("\nper scene and worker, seconds (wall: all shards | warm shards; CPU of the worker: all shards, share):")
    stages = [("scene", "scene_s"), ("  of it: settle", "settle_s"), ("render", "render_s"), *((f"label {g}", ("label_s", g)) for g in grippers), ("write", "write_s"), ("shard total", "seconds")]
    cpu_rows = [{**s["cpu"], "scenes": s["scenes"]} for s in shards]
    cpu_total = sum(r["seconds"] for r in cpu_rows)
    for name, key in stages:
        def total(rows):
            return sum(r[key[0]][key[1]] if isinstance(key, tuple) else r[key] for r in rows)

        def mean(rows):
            n = sum(r["scenes"][1] - r["scenes"][0] for r in rows)
            return total(rows) / n if n else float("nan")
        print(f"  {name:<24} {mean(shards):7.3f} | {mean(warm):7.3f}    CPU {mean(cpu_rows):7.3f} {100 * total(cpu_rows) / cpu_total:5.1f} %")
    cpu_per_scene = cpu_total / scenes
    print(f"  CPU time per scene and worker {cpu_per_scene:.3f} s -> {args.workers / cpu_per_scene:.2f} scenes/s if each of the "
          f"{args.workers} workers had a core to itself (derived from CPU time, not measured end to end)")
    setup = [s["setup_s"] for s in shards if s["setup_s"]]
    print(f"  worker set-up, once per worker: {', '.join(f'{x:.2f}' for x in setup)} s")
    settle_s, shard_s = sum(s["settle_s"] for s in shards), sum(s["seconds"] for s in shards)
    print(f"settle share of the shard time: {100 * settle_s / shard_s:.1f} % (all shards), "
          f"{100 * sum(s['settle_s'] for s in warm) / max(sum(s['seconds'] for s in warm), 1e-9):.1f} % (warm shards)")

    total_bytes = sum(info["bytes"].values())
    per_scene = total_bytes / info["scenes"]
    reader = DatasetReader(out)
    objects = [len(reader.read_scene(i, grippers=[]).document.objects) for i in range(min(info["scenes"], 64))]
    stores = ", ".join(f"{k} {v / info['scenes'] / 1e3:.1f} KB" for k, v in info["bytes"].items())
    print(f"\nbytes on disk per scene: {stores}; {per_scene / 1e3:.1f} KB in all")
    for g in grippers:
        print(f"grasps ({g}): {info['grippers'][g]['grasps']} = {info['grippers'][g]['grasps'] / info['scenes']:.0f} per scene")
    print(f"objects per scene (first {len(objects)} scenes): mean {sum(objects) / len(objects):.1f}, min {min(objects)}, max {max(objects)}")
    rate = scenes / wall
    print(f"projection to {PAPER_SCENES:,} scenes: {PAPER_SCENES * per_scene / 1e9:.1f} GB, "
          f"{PAPER_SCENES / rate / 3600:.1f} h at the end-to-end rate of this run")
    if not args.keep and args.out is None:
        shutil.rmtree(work, ignore_errors=True)
    elif args.keep:
        print(f"kept {out}")
    settle_cpu = sum(r["settle_s"] for r in cpu_rows)
    return {"rate": rate, "cpu_per_scene": cpu_per_scene, "settle_cpu_per_scene": settle_cpu / scenes, "load": load}


if __name__ == "__main__":
    main()
