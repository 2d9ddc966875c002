"""The jaw's angle and width trained over the whole foreground (the loss before ``loss_where``) against only
where a grasp has quality (``loss_where="quality"``, the plugin's head now): two runs of the same seed on the
same scenes, each evaluated with ``biggrasp evaluate --json``, their errors printed side by side. Nothing is
asserted; every figure is measured in this run.

    python benchmarks/bench_loss_masks.py [--data DIR | --scenes 24] [--steps 300] [--batch 4] [--network slim|paper]
                                          [--device cpu|cuda] [--gen-device cpu|cuda] [--workers N] [--out DIR] [--json PATH]

Without ``--data`` it generates ``--scenes`` built-in s1 scenes (240 x 240 px, 0.35 m table, up to 20
objects, dropped and not settled) labelled by the jaw into ``--out``/data (kept there and reused by a later
run with the same ``--out``). Both runs train with `biggrasp.network.train.train` (Adam, the step's depth
noise, the same batches), differing only in the head's ``loss_where`` of cos 2φ, sin 2φ and the width.

Printed: per error key the two models' eq. 25 errors on the held-out scenes, over every foreground pixel and
over the graspable ones (quality label > 0, what a planner reads at Q's peaks), with the training-means
prediction beside them, and each run's training seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GRIPPER = "jaw"
NETWORKS = {"slim": {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}, "paper": {}}


def _generate(data: Path, scenes: int, device: str, workers: int) -> None:
    if (data / "dataset.json").is_file():
        print(f"dataset: {data} (existing)")
        return
    t0 = time.perf_counter()
    command = [sys.executable, "-m", "biggrasp.cli", "generate", "--out", str(data), "--scenes", str(scenes), "--grippers", GRIPPER,
               "--scenario", "s1", "--settle", "none", "--workers", str(workers), "--shard-size", "16", "--device", device]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    print(f"dataset: {data}, {scenes} s1 scenes generated in {time.perf_counter() - t0:.1f} s")


def _registry(foreground: bool):
    """The registry, with the jaw's head as its plugin declares it, or (`foreground`) with every output's loss
    over the whole foreground, the loss before ``loss_where``."""
    from biggrasp.heads import NetworkHeadSpec
    from biggrasp.plugin_manager import load_registry

    registry = load_registry()
    if not foreground:
        return registry
    definition = registry.gripper(GRIPPER)
    declared = definition.network_head

    def everywhere(spec) -> NetworkHeadSpec:
        data = declared(spec).model_dump(mode="json")
        for branch in data["branches"]:
            for output in branch["outputs"]:
                output["loss_where"] = None
        return NetworkHeadSpec.parse(data)

    old = dataclasses.replace(definition, network_head=everywhere)
    return dataclasses.replace(registry, grippers={**registry.grippers, GRIPPER: old})


def _evaluate(data: Path, run: Path, device: str) -> dict:
    command = [sys.executable, "-m", "biggrasp.cli", "evaluate", "--data", str(data), "--checkpoint", str(run), "--json", "--workers", "0",
               "--device", device, "--record", str(run / "evaluate.mcap")]
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    (line,) = [x for x in done.stdout.splitlines() if x.startswith("{")]
    (entry,) = json.loads(line)["datasets"]
    return entry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None, help="a dataset with jaw labels (default: generate --scenes into --out/data)")
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test-fraction", type=float, default=0.25)
    parser.add_argument("--network", choices=sorted(NETWORKS), default="slim", help="slim: encoder channels 16, 8, 8 (CPU); paper: BIG-Net's")
    parser.add_argument("--device", default="cpu", help="training and evaluation device")
    parser.add_argument("--gen-device", default="cpu", help="Warp device of the labels when generating")
    parser.add_argument("--workers", type=int, default=1, help="generate's processes")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--out", type=Path, default=None, help="folder of the dataset and the two runs (default: a new temporary one)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))  # the evaluate subprocesses too
    import torch

    from biggrasp.network.train import TrainConfig, train

    torch.set_num_threads(args.threads)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_loss_masks-"))
    data = args.data or out / "data"
    if args.data is None:
        _generate(data, args.scenes, args.gen_device, args.workers)
    config = TrainConfig.parse({"data": str(data), "gripper": GRIPPER, "epochs": 1_000_000, "max_steps": args.steps, "batch": args.batch,
                                "lr": args.lr, "seed": args.seed, "test_fraction": args.test_fraction, "checkpoint_every": args.steps,
                                "sample_images": 0, "network": NETWORKS[args.network]})
    runs = {"foreground": True, "where Q > 0": False}
    results: dict[str, dict] = {}
    for name, foreground in runs.items():
        run = out / ("run-foreground" if foreground else "run-where-quality")
        cuda = args.device.startswith("cuda")
        t0 = time.perf_counter()
        summary = train(config, run, device=args.device, workers=0, progress=False, registry=_registry(foreground),
                        cache=not cuda, preload="device" if cuda else "none")
        seconds = time.perf_counter() - t0
        results[name] = {"train_s": seconds, "train_summary_s": summary.get("seconds"), "evaluate": _evaluate(data, run, args.device)}
        print(f"{name}: {args.steps} steps of {args.batch} in {seconds:.1f} s ({run})")

    first = results["foreground"]["evaluate"]
    print(f"\n{GRIPPER}, {first['scenes']} held-out scenes ({first['image'][0]} x {first['image'][1]} px): {first['pixels']:,} foreground pixels, "
          f"{first['graspable_pixels']:,} graspable (quality label > 0, {first['graspable_pixels'] / max(first['pixels'], 1):.1%})")
    print(f"network {args.network}, {args.steps} steps of {args.batch}, lr {args.lr}, seed {args.seed}, device {args.device}, {args.threads} thread(s)\n")
    header = f"{'pixels':<11} {'error':<15} {'loss over foreground':>21} {'loss where Q > 0':>17} {'new / old':>10} {'training means':>15}"
    print(header)
    print("-" * len(header))
    for pixels, key, base in (("foreground", "errors", "baseline_errors"), ("graspable", "errors_graspable", "baseline_errors_graspable")):
        old, new = results["foreground"]["evaluate"][key], results["where Q > 0"]["evaluate"][key]
        means = results["foreground"]["evaluate"].get(base) or {}
        for error in old:
            ratio = new[error] / old[error] if old[error] else float("nan")
            print(f"{pixels:<11} {error:<15} {old[error]:>21.4f} {new[error]:>17.4f} {ratio:>10.3f} {means.get(error, float('nan')):>15.4f}")
    if args.json is not None:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "results": results}, indent=1))


if __name__ == "__main__":
    main()
