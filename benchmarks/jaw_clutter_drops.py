"""Why the parallel jaw drops its lifts in clutter: every drop of clutter-removal rounds examined against
Coulomb friction's closed form, and the outcome counts of finger configurations on the same piles side by side.

Rounds are the benchmark's (`biggrasp pick --gripper jaw`): round r is the pile of scene seed r of the object
set and layout, cleared with the planner's grasps (the planner seeded with r), one process. The jaw's executor
is watched by a subclass that only reads PhysX: at the grip and at every step of the lift and the hold it
records the fingers' contacts on the gripped object (points, normals, normal forces |impulse| / dt) and the
object's other contacts (the table, neighbours). Every attempt that ends `dropped during lift` or `slipped`
is classified, first match:

1. ``quality 0``: the planner attempted a grasp its labels reject (quality 0; the centroid planner takes the
   best grasp near the mass centre whatever its quality), with the label's failure at the reached pose;
2. ``neighbour``: another object pressed on it during the lift harder than its weight;
3. ``outside the friction cone at the grip``: Coulomb's closed form on the contacts PhysX reports once the
   fingers squeeze says friction cannot hold it: a finger's force-weighted contact normal lies more than
   atan(mu) from the closing axis (its squeeze slides the contact: a face turned against the finger, a
   fingertip edge on a steep slope), or the most friction can carry along the approach,
   sum_i N_i (mu sqrt(1 - n_iz^2) - n_iz) (n_i the object's outward normal at contact i, world frame: a
   contact on a surface facing up pushes the object down), is below m g: physics;
4. ``squeeze lost``: the closed form held at the grip, but the fingers' normal forces fell below a quarter of
   the grip's before the slip (an anchored squeeze spring running out of travel);
5. ``slid from inside the cone``: the closed form held at the grip, yet the contacts slid (later outside the
   cone, or friction's capacity along the approach below m (g + a)): the solver did not give the friction the
   closed form allows;
6. ``held by the closed form``: none of these.

With ``--verbose`` every drop is printed with its numbers (mass, m g, 2 mu F, the label's quality and depth,
the fingers' contacts at the grip: count, normal forces, tilt from the closing axis, height above the
fingertips and against the mass centre, the object's extent along the approach; the closed form at its worst
step; the turn and slide when it was declared dropped; its neighbours). The table at the end gives each
configuration's attempts, outcomes and drop classes.

    python benchmarks/jaw_clutter_drops.py --objects household --layout isolated --rounds 10 [--verbose]
    python benchmarks/jaw_clutter_drops.py --compare '{"squeeze_follows": false}' '{}'   # before / after
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

CLASSES = ("quality 0", "neighbour", "outside the friction cone at the grip", "squeeze lost", "slid from inside the cone", "held by the closed form")


def contacts_of(world, fingers, target: int) -> dict:
    """PhysX's contacts of object `target` now: per finger the points (world), the object's outward normals
    (world) and the normal forces (N); the other bodies' total contact force on it by name."""
    dt = world.timestep_s
    name = world.bodies[target].entity.name
    finger_names = [e.name for e in fingers.entities]
    owners = {b.entity.name: oid for oid, b in world.bodies.items()}
    per_finger = [{"p": [], "n": [], "N": []} for _ in finger_names]
    others: dict[str, float] = {}
    for contact in world.world.get_contacts():
        a, b = (x.entity.name for x in contact.bodies)
        if name not in (a, b):
            continue
        other = b if a == name else a
        sign = 1.0 if a == name else -1.0
        for p in contact.points:
            impulse = np.asarray(p.impulse, dtype=np.float64)
            force = float(np.linalg.norm(impulse)) / dt
            if other in finger_names:
                if p.separation > 5e-4 and force == 0.0:
                    continue
                k = finger_names.index(other)
                per_finger[k]["p"].append(np.asarray(p.position, dtype=np.float64))
                per_finger[k]["n"].append(-sign * np.asarray(p.normal, dtype=np.float64))  # PhysX's normal points into the first body
                per_finger[k]["N"].append(force)
            else:
                key = f"object {owners[other]}" if other in owners else other
                others[key] = others.get(key, 0.0) + force
    return {"fingers": per_finger, "others": others}


def friction_capacity(contacts: dict, mu: float) -> tuple[float, list[float], list[float]]:
    """The most the finger contacts' friction can carry upwards (N): sum_i N_i (mu sqrt(1 - n_iz^2) - n_iz),
    with each finger's total normal force and its force-weighted tilt of the outward normal from horizontal (deg)."""
    capacity, normal, tilt = 0.0, [], []
    for f in contacts["fingers"]:
        if not f["p"]:
            normal.append(0.0)
            tilt.append(float("nan"))
            continue
        N = np.array(f["N"])
        nz = np.clip(np.array(f["n"])[:, 2], -1.0, 1.0)
        capacity += float(np.sum(N * (mu * np.sqrt(1.0 - nz**2) - nz)))
        normal.append(float(N.sum()))
        w = N / N.sum() if N.sum() > 0 else np.full(len(N), 1.0 / len(N))
        tilt.append(math.degrees(math.asin(float(np.clip(np.sum(w * nz), -1.0, 1.0)))))
    return capacity, normal, tilt


def cone_angle(contacts: dict, closing_axis: np.ndarray) -> float:
    """The largest angle (deg) between a finger's force-weighted outward contact normal and the closing axis:
    beyond atan(mu) the finger's squeeze, along the closing axis, slides its contact."""
    worst = 0.0
    for f in contacts["fingers"]:
        if f["p"]:
            N = np.array(f["N"])
            w = N / N.sum() if N.sum() > 0 else np.full(len(N), 1.0 / len(N))
            n = np.sum(np.array(f["n"]) * w[:, None], axis=0)
            n /= max(1e-12, float(np.linalg.norm(n)))
            worst = max(worst, math.degrees(math.acos(min(1.0, abs(float(n @ closing_axis))))))
    return worst


def _angle(R: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))


def watched_executor(base_cls, spec, config, log: dict):
    """`base_cls(spec, config)` whose grip and holding record PhysX's contacts into `log` (changing nothing)."""
    from biggrasp.quality import STANDARD_GRAVITY_M_S2

    mu = spec.friction

    class Watched(base_cls):
        def grip(self, world, pose, depth_m):
            grip = super().grip(world, pose, depth_m)
            log.clear()
            if grip.held:
                tcp = world.tcp_T()
                log.update({"grip": grip, "tcp0": tcp, "obj0": world.object_T(grip.target), "contacts0": contacts_of(world, self.fingers, grip.target),
                            "t0": world.time_s, "steps": [], "v": 0.0, "z": float(tcp[2, 3]), "mass": float(world.bodies[grip.target].model.mass_kg)})
            return grip

        def holding(self, world, grip) -> bool:
            ok = super().holding(world, grip)
            if not log or grip.target not in world.bodies:
                return ok
            tcp = world.tcp_T()
            z = float(tcp[2, 3])
            v = (z - log["z"]) / world.timestep_s
            a = (v - log["v"]) / world.timestep_s
            log["z"], log["v"] = z, v
            T = world.object_T(grip.target)
            expected = tcp @ grip.handle
            contacts = contacts_of(world, self.fingers, grip.target)
            capacity, normal, tilt = friction_capacity(contacts, mu)
            log["steps"].append({"t": world.time_s - log["t0"], "rise": z - float(log["tcp0"][2, 3]), "load": log["mass"] * (STANDARD_GRAVITY_M_S2 + a),
                                 "capacity": capacity, "N": normal, "tilt": tilt, "cone": cone_angle(contacts, tcp[:3, 0]), "others": contacts["others"], "ok": ok,
                                 "turn": math.degrees(_angle(expected[:3, :3].T @ T[:3, :3])), "slide": float(np.linalg.norm(T[:3, 3] - expected[:3, 3]))})
            return ok

    return Watched(spec, config)


def describe(log: dict, model_obj, spec, result) -> dict:
    """A drop's numbers and its class (the module docstring's order)."""
    grip = log["grip"]
    inv0 = np.linalg.inv(log["tcp0"])
    T0 = log["obj0"]
    verts = model_obj.mesh.vertices @ T0[:3, :3].T + T0[:3, 3]
    along = -verts @ log["tcp0"][:3, 2]  # heights along the approach (world up for a vertical approach)
    com = T0[:3, :3] @ model_obj.centre_of_mass + T0[:3, 3]
    tip = -float(log["tcp0"][:3, 3] @ log["tcp0"][:3, 2])
    capacity0, normal0, tilt0 = friction_capacity(log["contacts0"], spec.friction)
    fingers = []
    for f in log["contacts0"]["fingers"]:
        if f["p"]:
            h = -np.array(f["p"]) @ log["tcp0"][:3, 2]
            fingers.append({"points": len(f["p"]), "above_tip_mm": [1000 * float(h.min() - tip), 1000 * float(h.max() - tip)]})
        else:
            fingers.append({"points": 0})
    steps = log["steps"]
    before = [s for s in steps if s["ok"]] or steps[:1]
    worst = min(before, key=lambda s: s["capacity"] - s["load"]) if before else None
    cone = max((s["cone"] for s in before), default=0.0)
    cone0 = cone_angle(log["contacts0"], log["tcp0"][:3, 0])
    final = steps[-1] if steps else None
    neighbour = max((v for s in before for k, v in s["others"].items() if k.startswith("object")), default=0.0)
    out = {"object": grip.target, "mass_g": 1000 * float(model_obj.mass_kg), "mg_n": grip.weight_n, "limit_n": grip.force_limit_n, "reason": result.reason,
           "quality": None if result.grasp is None or not np.isfinite(result.grasp.quality) else float(result.grasp.quality),
           "label_failure": int(grip.evaluation["failure"]) if "failure" in grip.evaluation else None,
           "depth_mm": None if result.grasp is None else 1000 * float(result.grasp.depth_m),
           "extent_mm": 1000 * float(along.max() - along.min()), "tip_above_bottom_mm": 1000 * float(tip - along.min()),
           "com_above_tip_mm": 1000 * float(-com @ log["tcp0"][:3, 2] - tip), "com_off_axis_mm": [1000 * float(v) for v in (inv0 @ np.r_[com, 1.0])[:2]],
           "grip_N": normal0, "grip_tilt_deg": tilt0, "grip_capacity_n": capacity0, "fingers": fingers, "neighbour_n": neighbour}
    if worst is not None:
        out.update({"worst": {k: worst[k] for k in ("t", "rise", "load", "capacity", "N", "tilt")}, "cone_deg": cone, "grip_cone_deg": cone0})
    if final is not None:
        out.update({"t_s": final["t"], "rise_mm": 1000 * final["rise"], "turn_deg": final["turn"], "slide_mm": 1000 * final["slide"]})
    out["last_N"] = before[-1]["N"] if before else [0.0, 0.0]
    cls = classify(out, spec.friction)
    out["class"] = cls
    return out


def classify(d: dict, mu: float) -> str:
    """A drop's class from its numbers (`describe`), first match of `CLASSES` (see the module docstring)."""
    cone = math.degrees(math.atan(mu))
    if d["quality"] is not None and d["quality"] <= 0.0:
        return "quality 0"
    if d["neighbour_n"] > max(d["mg_n"], 0.05):
        return "neighbour"
    if d.get("grip_cone_deg", 0.0) > cone or d["grip_capacity_n"] < d["mg_n"]:
        return "outside the friction cone at the grip"
    if sum(d["last_N"]) < 0.25 * sum(d["grip_N"]):
        return "squeeze lost"
    if d.get("cone_deg", 0.0) > cone or ("worst" in d and d["worst"]["capacity"] < d["worst"]["load"]):
        return "slid from inside the cone"
    return "held by the closed form"


def format_drop(d: dict) -> str:
    from biggrasp.plugins.jaw.rules import FAILURES

    failure = d["label_failure"]
    names = [n for bit, n in FAILURES.items() if failure is not None and failure & bit]
    w = d.get("worst", {})
    lines = [f"{d['name']} (object {d['object']}) {d['mass_g']:.0f} g, m g {d['mg_n']:.2f} N, 2 mu F {d['limit_n']:.1f} N: {d['class']} ({d['reason']})",
             f"label quality {d['quality']:.3f}, depth {d['depth_mm']:.1f} mm, at the reached pose {failure} {names}; extent along the approach {d['extent_mm']:.0f} mm,"
             f" fingertips {d['tip_above_bottom_mm']:.0f} mm above its lowest point, mass centre {d['com_above_tip_mm']:.0f} mm above them, {d['com_off_axis_mm'][0]:.0f}, {d['com_off_axis_mm'][1]:.0f} mm off the axis",
             f"grip: N {d['grip_N'][0]:.1f} / {d['grip_N'][1]:.1f} N, tilt {d['grip_tilt_deg'][0]:.0f} / {d['grip_tilt_deg'][1]:.0f} deg, friction up to {d['grip_capacity_n']:.1f} N, "
             f"contacts {[(f['points'], [round(v, 1) for v in f.get('above_tip_mm', [])]) for f in d['fingers']]} (points, mm above the fingertips)",
             f"worst step: t {w.get('t', float('nan')):.2f} s, rise {1000 * w.get('rise', float('nan')):.1f} mm, N {[round(v, 1) for v in w.get('N', [])]}, "
             f"tilt {[round(v, 1) for v in w.get('tilt', [])]} deg, friction up to {w.get('capacity', float('nan')):.2f} N against m (g + a) {w.get('load', float('nan')):.2f} N; "
             f"normals off the closing axis up to {d.get('grip_cone_deg', float('nan')):.0f} deg at the grip, {d.get('cone_deg', float('nan')):.0f} deg before the slip",
             f"dropped at t {d.get('t_s', float('nan')):.2f} s, TCP risen {d.get('rise_mm', float('nan')):.0f} mm, turned {d.get('turn_deg', float('nan')):.1f} deg, slid {d.get('slide_mm', float('nan')):.1f} mm; "
             f"neighbours up to {d['neighbour_n']:.2f} N"]
    return "\n    ".join(lines)


def paired(args, configs, rows, pipeline, model, spec, registry) -> None:
    """`--paired`: the rounds with the first configuration, then each of their attempts picked again from the pile
    as it was when it began, on a fresh world, with every configuration (filling `rows`)."""
    from biggrasp.plugins.jaw.executor import FingerConfig, JawExecutor
    from biggrasp.sim import pick as pick_module
    from biggrasp.sim.pick import DROPPED, SLIPPED, PickConfig, pick_once
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import declutter_round

    attempts = []
    original_pick = pick_module.PickSimulation.pick
    for r in range(args.first, args.first + args.rounds):
        scene = pipeline.scene(r)

        def pick(self, grasp, plan=None, _r=r):
            attempts.append((_r, self.scene(), grasp))
            return original_pick(self, grasp, plan)

        pick_module.PickSimulation.pick = pick
        try:
            declutter_round(pipeline, scene, model, JawExecutor(spec, FingerConfig.parse(json.loads(configs[0]))), make_planner(args.planner, "jaw", registry), r,
                            PickConfig(sample_s=None))
        finally:
            pick_module.PickSimulation.pick = original_pick
    print(f"{len(attempts)} attempts of {args.rounds} rounds", flush=True)
    for c in configs:
        row = rows[c]
        row["outcomes"] = []
        for r, scene, grasp in attempts:
            log: dict = {}
            executor = watched_executor(JawExecutor, spec, FingerConfig.parse(json.loads(c)), log)
            result = pick_once(scene, grasp, executor, pipeline.collision_parts, PickConfig(sample_s=None))
            row["physics_s"] += result.timings["physics"]
            row["attempts"] += 1
            row["successes"] += int(result.success)
            row["reasons"][result.reason] = row["reasons"].get(result.reason, 0) + 1
            row["outcomes"].append(result.reason)
            if result.reason in (DROPPED, SLIPPED) and log.get("steps"):
                models = {o.id: m for o, m in zip(scene.document.objects, scene.models)}
                d = describe(log, models[log["grip"].target], spec, result)
                d["name"] = next(o.name for o in scene.document.objects if o.id == d["object"])
                row["classes"][d["class"]] = row["classes"].get(d["class"], 0) + 1
                row["drops"].append({"round": r, **d})
                if args.verbose:
                    print(f"[{c}] round {r}: {format_drop(d)}", flush=True)
        print(f"[{c}] {row['successes']} of {row['attempts']}: {row['reasons']}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="household")
    parser.add_argument("--layout", choices=("isolated", "stacked"), default="isolated")
    parser.add_argument("--planner", default="centroid")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--first", type=int, default=0, help="first round (scene seed)")
    parser.add_argument("--per-round", type=int, default=5)
    parser.add_argument("--compare", nargs="*", default=None, help="FingerConfig overrides (JSON) of each configuration, counted side by side on the same piles")
    parser.add_argument("--device", default="cpu", help="Warp device of rendering and labels (physics is PhysX on the CPU)")
    parser.add_argument("--paired", action="store_true", help="run the rounds once with the first configuration and pick every one of their attempts (the pile as it was, the grasp) again "
                        "on a fresh world with each configuration: the same grasps on the same piles")
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--json", default="", help="write every drop's numbers here")
    args = parser.parse_args()

    from biggrasp.labelling import make_contact_model
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugins.jaw.executor import FingerConfig, JawExecutor
    from biggrasp.sim import pick as pick_module
    from biggrasp.sim.benchmark import PickBenchmarkConfig, check_benchmark
    from biggrasp.sim.pick import DROPPED, SLIPPED, PickConfig
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import declutter_round

    cell = PickBenchmarkConfig.parse({"gripper": "jaw", "planner": args.planner, "objects": args.objects, "layout": args.layout, "rounds": args.rounds,
                                      "objects_per_round": args.per_round, "seed": 0, "sample_s": None, "device": args.device})
    registry, definition, spec = check_benchmark(cell)
    pipeline = ScenePipeline(cell.pipeline_config(), registry)
    model = make_contact_model(definition, spec, args.device)
    configs = args.compare if args.compare else ["{}"]
    rows = {c: {"attempts": 0, "successes": 0, "reasons": {}, "classes": {}, "drops": [], "physics_s": 0.0} for c in configs}
    original_pick = pick_module.PickSimulation.pick
    if args.paired:
        paired(args, configs, rows, pipeline, model, spec, registry)
    for r in ([] if args.paired else range(args.first, args.first + args.rounds)):
        scene = pipeline.scene(r)
        names = {o.id: o.name for o in scene.document.objects}
        models = {o.id: m for o, m in zip(scene.document.objects, scene.models)}
        for c in configs:
            log: dict = {}
            drops: list[dict] = []
            executor = watched_executor(JawExecutor, spec, FingerConfig.parse(json.loads(c)), log)

            def pick(self, grasp, plan=None, _log=log, _drops=drops):
                result = original_pick(self, grasp, plan)
                if result.reason in (DROPPED, SLIPPED) and _log.get("steps"):
                    d = describe(_log, models[_log["grip"].target], spec, result)
                    d["name"] = names.get(d["object"], "?")
                    _drops.append(d)
                return result

            pick_module.PickSimulation.pick = pick
            try:
                result = declutter_round(pipeline, scene, model, executor, make_planner(args.planner, "jaw", registry), r, PickConfig(sample_s=None))
            finally:
                pick_module.PickSimulation.pick = original_pick
            row = rows[c]
            row["physics_s"] += result.seconds["physics"]
            row["attempts"] += len(result.attempts)
            row["successes"] += result.successes
            for a in result.attempts:
                row["reasons"][a.result.reason] = row["reasons"].get(a.result.reason, 0) + 1
            for d in drops:
                row["classes"][d["class"]] = row["classes"].get(d["class"], 0) + 1
                row["drops"].append({"round": r, **d})
                if args.verbose:
                    print(f"[{c}] round {r}: {format_drop(d)}", flush=True)
            print(f"[{c}] round {r}: {len(result.attempts)} attempts, {result.successes} successes: {', '.join(a.result.reason for a in result.attempts)}", flush=True)
    print(f"\n{args.objects} {args.layout}, {args.planner}, rounds {args.first}-{args.first + args.rounds - 1} of {args.per_round} objects"
          f"{' (the attempts of the rounds with the first configuration, each picked again on a fresh world with every configuration)' if args.paired else ''}\n")
    print("| fingers | attempts | successes | outcomes | drops by class | physics s |")
    print("|---|---|---|---|---|---|")
    for c, row in rows.items():
        reasons = ", ".join(f"{v} {k}" for k, v in sorted(row["reasons"].items(), key=lambda kv: -kv[1]))
        classes = ", ".join(f"{row['classes'][k]} {k}" for k in CLASSES if k in row["classes"])
        print(f"| {c} | {row['attempts']} | {row['successes']} | {reasons} | {classes} | {row['physics_s']:.1f} |")
    if args.paired and len(configs) > 1:
        changes: dict[str, int] = {}
        for a, b in zip(rows[configs[0]]["outcomes"], rows[configs[-1]]["outcomes"]):
            if a != b:
                changes[f"{a} -> {b}"] = changes.get(f"{a} -> {b}", 0) + 1
        print(f"\nattempts whose outcome changed from the first configuration to the last: {changes}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))


if __name__ == "__main__":
    main()
