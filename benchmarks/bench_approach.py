"""The bignet planner's approach axis and gripping step, side by side on the same piles.

    python benchmarks/bench_approach.py [--objects household] [--layout stacked] [--rounds 25] [--seed 0]
        [--variants network,depth,network+model-step,depth+model-step,labels] [--workers 2] [--device cpu]

Every variant picks with the network's pixel (the shipped model of the gripper, or --checkpoint) on the same
piles (round r: scene seed seed + r, 5 objects a pile), and differs in the pose taken there:

- ``network``: the predicted direction and the predicted step (the planner as it shipped);
- ``depth``: the depth image's surface normal at the pixel, smoothed over 10 mm as the labels' axis is
  (`biggrasp.render.depth_normals`), and the predicted step;
- ``network+model-step`` / ``depth+model-step``: the same axes, gripping as deep as the contact model's step
  at that pose on the simulated scene (what the labels' step would be there; a planner cannot know it);
- ``labels``: the simulator's labels' pose and step at the pixel (the upper bound of a perfect pose).

Printed per variant: rounds, attempts, grasp success with its 95 % Wilson interval, the failure reasons,
wall seconds; then the ``no seal`` attempts by the executor's first unmet condition at the reached pose (the
face more than 3 mm short of the surface, the model finding no contact, the pad's target the table, no
holding force), the median |predicted step - the model's step| over all
attempts and the median predicted and model steps of the no-seal attempts. Variants run in `--workers` processes (one variant each at a
time), every one on the same piles. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

VARIANTS = ("network", "depth", "network+model-step", "depth+model-step", "labels")


def make_variant(name: str, checkpoint: str, gripper: str):
    """The planner of a variant (see the module docstring); its `log` gets the predicted step and the contact
    model's step at the pose (metres) of every grasp it chooses."""
    from biggrasp.render.depth_normals import ApproachConfig
    from biggrasp.sim.planners import BigNetPlanner, Choice, grasp_of

    approach = ApproachConfig(source="depth" if name.startswith("depth") else "network")
    model_step = name.endswith("+model-step")

    class Variant(BigNetPlanner):

        def gripping_depth(self, ranked, evaluated):
            from biggrasp.network.plan import STEP_MAP

            predicted = float(ranked.values[STEP_MAP][0])
            self.log.append({"step_predicted_m": predicted, "step_model_m": float(evaluated.depth_m)})
            return evaluated.depth_m if model_step else super().gripping_depth(ranked, evaluated)

    class Labels(BigNetPlanner):

        def choose(self, view, scene, model, executor, rng):
            from biggrasp.grasp_picking import pick_grasps
            from biggrasp.layers import top_layer_mask
            from biggrasp.network.plan import STEP_MAP, network_outputs

            if not view.mask.any():
                return Choice(None, 0)
            decoding = self.network.head.decoding
            preferred = top_layer_mask(view, scene) if decoding.prefer_top_layer else None
            ranked = pick_grasps(network_outputs(self.network, view.depth), view.mask, view, decoding.with_updates(max_grasps=1), preferred,
                                 extra_maps=(STEP_MAP,))
            if len(ranked.pixels) == 0:
                return Choice(None, 0)
            u, v = (int(x) for x in ranked.pixels[0])
            labels = model.label(view, scene)
            if not labels.mask[v, u]:
                return Choice(None, 0)
            grasp = grasp_of(labels, view, executor, v, u)
            self.log.append({"step_predicted_m": float(ranked.values[STEP_MAP][0]), "step_model_m": float(grasp.depth_m)})
            return Choice(grasp, 1)

    cls = Labels if name == "labels" else Variant
    planner = cls(checkpoint, gripper, approach)
    planner.log = []
    planner.name = name
    return planner


NO_SEAL_CAUSES = ("face short of the surface", "model: no contact", "on the table", "no holding force", "other")


def no_seal_cause(result, tolerance_m: float) -> str:
    """Which of the executor's conditions a ``no seal`` attempt failed (its grip's evaluation at the reached
    pose), the first that applies in the order of `NO_SEAL_CAUSES`."""
    evaluation = result.grip.evaluation if result.grip is not None else None
    if not evaluation:
        return "other"
    if evaluation.get("gap_m", 0.0) > tolerance_m:
        return "face short of the surface"
    if not evaluation.get("contact", True):
        return "model: no contact"
    if evaluation.get("target", 0) < 1:
        return "on the table"
    if evaluation.get("force_n", 0.0) <= 0.0:
        return "no holding force"
    return "other"


def run_variant(name: str, checkpoint: str, gripper: str, objects: str, layout: str, rounds: int, seed: int, per_round: int, device: str) -> dict:
    from biggrasp.labelling import make_contact_model
    from biggrasp.pipeline import ScenePipeline, objects_config
    from biggrasp.plugin_manager import load_registry
    from biggrasp.sim.benchmark import make_executor, pile_pipeline_config, summarise
    from biggrasp.sim.rounds import declutter_round

    t0 = time.perf_counter()
    registry = load_registry()
    definition = registry.gripper(gripper)
    spec = definition.spec_model.parse({})
    model = make_contact_model(definition, spec, device)
    pipeline = ScenePipeline(pile_pipeline_config(objects_config(objects).model_dump(mode="json"), layout, per_round, device), registry)
    planner = make_variant(name, checkpoint, gripper)
    records, step_gaps = [], []
    no_seal = dict.fromkeys(NO_SEAL_CAUSES, 0)
    no_seal_steps = []
    for k in range(rounds):
        t1 = time.perf_counter()
        scene = pipeline.scene(seed + k)
        scene_s = time.perf_counter() - t1
        planner.log.clear()
        executor = make_executor(definition, spec)
        result = declutter_round(pipeline, scene, model, executor, planner, seed + k)
        for attempt, chosen in zip(result.attempts, planner.log):
            step_gaps.append(abs(chosen["step_predicted_m"] - chosen["step_model_m"]))
            if attempt.result.reason != "no seal":
                continue
            no_seal[no_seal_cause(attempt.result, executor.contact_tolerance_m)] += 1
            no_seal_steps.append((chosen["step_predicted_m"], chosen["step_model_m"]))
        records.append({"objects": result.objects, "successes": result.successes, "removed": result.removed, "end": result.end,
                        "attempts": [{"reason": a.result.reason} for a in result.attempts],
                        "seconds": {**result.seconds, "scene": scene_s, "total": time.perf_counter() - t1}})
    summary = summarise(records)
    return {"variant": name, **{k: summary[k] for k in ("rounds", "attempts", "successes", "grasp_success_rate", "grasp_success_ci95", "reasons")},
            "no_seal": no_seal, "median_step_difference_mm": 1000 * float(np.median(step_gaps)) if step_gaps else None,
            "no_seal_median_steps_mm": [1000 * float(x) for x in np.median(no_seal_steps, axis=0)] if no_seal_steps else None,
            "wall_s": time.perf_counter() - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gripper", default="chameleon_dhef")
    parser.add_argument("--checkpoint", default=None, help="default: the gripper's shipped model")
    parser.add_argument("--objects", default="household")
    parser.add_argument("--layout", default="stacked", choices=("isolated", "stacked"))
    parser.add_argument("--rounds", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects-per-round", type=int, default=5)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="Warp device of rendering and labels")
    parser.add_argument("--json", action="store_true", help="also print every row as a JSON line")
    args = parser.parse_args()
    from biggrasp.models import require_default_checkpoint

    checkpoint = args.checkpoint or str(require_default_checkpoint(args.gripper, "--checkpoint: no shipped model of the gripper"))
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variants {unknown}; choose from {', '.join(VARIANTS)}")
    print(f"{args.gripper} on {args.rounds} {args.layout} {args.objects} piles of {args.objects_per_round} from seed {args.seed}; {checkpoint}; "
          f"{args.workers} workers, load {os.getloadavg()[0]:.2f}", flush=True)
    jobs = [(v, checkpoint, args.gripper, args.objects, args.layout, args.rounds, args.seed, args.objects_per_round, args.device) for v in variants]
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as pool:
            rows = list(pool.map(run_variant, *zip(*jobs)))
    else:
        rows = [run_variant(*job) for job in jobs]
    print(f"{'variant':20s} {'rounds':>6s} {'attempts':>8s}  {'grasp success (95 % CI)':24s} {'wall s':>7s}  failures")
    for r in rows:
        rate = f"{100 * r['grasp_success_rate']:.1f} % ({100 * r['grasp_success_ci95'][0]:.1f}-{100 * r['grasp_success_ci95'][1]:.1f})" if r["attempts"] else "-"
        failures = ", ".join(f"{n} {k}" for k, n in r["reasons"].items() if k != "success")
        print(f"{r['variant']:20s} {r['rounds']:6d} {r['attempts']:8d}  {rate:24s} {r['wall_s']:7.0f}  {failures}")
    print("no seal, by the executor's first unmet condition at the reached pose; median |predicted step - model step| over all attempts; "
          "median predicted and model step of the no-seal attempts")
    for r in rows:
        causes = ", ".join(f"{n} {cause}" for cause, n in r["no_seal"].items() if n) or "none"
        step = "-" if r["median_step_difference_mm"] is None else f"{r['median_step_difference_mm']:.2f} mm"
        steps = "-" if r["no_seal_median_steps_mm"] is None else "{:.2f} / {:.2f} mm".format(*r["no_seal_median_steps_mm"])
        print(f"{r['variant']:20s} {causes}; {step}; {steps}")
    print(f"load {os.getloadavg()[0]:.2f}")
    if args.json:
        for r in rows:
            print(json.dumps(r))


if __name__ == "__main__":
    main()
