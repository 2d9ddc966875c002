"""Why do the oracle's chosen grasps of a cup or pad fail with "no seal" at the reached pose? Each such attempt classified.

Runs `biggrasp pick`'s rounds (`declutter_round`, one process) with the planner's labels and the executor's grip
watched: at the grip, the contact model is evaluated at the planned pose (the chosen label's) and at the reached TCP
pose, each on the pile as it was labelled and on the pile as the arm found it (the scene re-built from the simulated
poses, as the executor does). Every "no seal" attempt is then put in one class:

- ``label/evaluate differ``: the label's own pose on the labelled pile does not seal (or hold) when evaluated again
  (a disagreement between the labels and the executor's model at one pose: a bug);
- ``the TCP target differs from the label's pose``: the executor's conditions fail on the labelled pile at the TCP
  pose the arm was sent to (a pad's: its gripping step S past the surface point, where the label's pose is the
  pixel's surface point);
- ``pile moved``: the planned pose no longer seals on the pile as the arm found it; split by whether any robot
  link touched an object on the way (a contact in PhysX since the choice: the approach pushed the pile) or not
  (the pile was still moving);
- ``reached pose``: the planned pose still seals there, the reached one does not: the arm's tracking error, or the
  tool's turn about its axis, which the IK leaves free (each row says whether the reached position seals with the
  label's frame, and the planned position with the reached frame);
- ``gap``: the reached pose seals but its face rests farther than the executor's contact tolerance from the
  surface (the executor's own check);
- ``other``.

A TCP pose is evaluated as the executor does, along its axis at the grasp's depth back from the TCP (where the label
was posed: the pad's gripping step S; 0 for a cup); the reached TCP itself is evaluated too. For each it prints the
reached pose's distance from the planned one (position along and across the approach, and the angle between the
axes), the failure bits at both poses, how far the chosen pixel lies inside its object's holding
region of the label map (pixels and millimetres, Euclidean distance transform), and the seal's robustness at the
planned pose: the fraction of poses moved 1, 2, 4 mm across the approach (8 directions) or tilted 1, 2, 4 degrees
(8 directions) that still seal on the labelled pile.

    python benchmarks/seal_failures.py --gripper suction --objects household --layout stacked --rounds 10 [--json out.json] [--lip-frame pose]
    python benchmarks/seal_failures.py --gripper chameleon_dhef --objects adversarial --layout stacked --rounds 20 [--grip-at tcp]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter

import numpy as np

OFFSETS_M = (0.001, 0.002, 0.004)
TILTS_DEG = (1.0, 2.0, 4.0)


def seal_bits(result, gripper: str) -> str:
    """The failure bits of a suction result as names; the pad's chain end and contact otherwise."""
    if gripper == "suction":
        from biggrasp.plugins.suction.rules import FAILURES

        bits = int(result.extras["failure"][0])
        return "+".join(name for bit, name in FAILURES.items() if bits & bit) or "sealed"
    return f"contact F {float(result.force_n[0]):.1f} N" if bool(result.contact[0]) else "no contact"


def engages(result) -> bool:
    """The model's mechanism engages an object with a holding force (a seal; the pad's F_z > 0)."""
    return bool(result.contact[0]) and int(result.target[0]) >= 1 and float(result.force_n[0]) > 0.0


def holds_at(result, executor, tcp_T: np.ndarray | None, world_bodies) -> tuple[bool, float]:
    """Whether the executor's conditions hold for `result` (contact on an object with force > 0, face within
    its tolerance when `tcp_T` is given) and the face's gap (NaN without `tcp_T`)."""
    gap = float("nan") if tcp_T is None else executor.gap_m(result, tcp_T)
    target = int(result.target[0])
    ok = bool(result.contact[0]) and target >= 1 and target in world_bodies and float(result.force_n[0]) > 0.0
    return ok and (tcp_T is None or gap <= executor.contact_tolerance_m), gap


def tcp_of(position: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """A TCP pose (4, 4) at `position` with z = -approach (x arbitrary)."""
    from biggrasp.grasps import approach_frames

    frame = approach_frames(np.asarray(approach, dtype=np.float64)[None])[0]
    T = np.eye(4)
    T[:3, :3] = np.stack([frame[:, 0], -frame[:, 1], -frame[:, 2]], axis=-1)
    T[:3, 3] = position
    return T


def perturbed(pose, offsets_m=OFFSETS_M, tilts_deg=TILTS_DEG):
    """The poses around `pose` (one GraspPoses): moved across the approach by each offset, tilted by each angle, 8
    directions each; (GraspPoses, labels)."""
    from biggrasp.grasps import GraspPoses

    p = pose.position[0]
    R = pose.rotation[0]
    x, y, a = R[:, 0], R[:, 1], R[:, 2]
    positions, approaches, labels = [], [], []
    for k in range(8):
        phi = 2.0 * math.pi * k / 8
        d = math.cos(phi) * x + math.sin(phi) * y
        for off in offsets_m:
            positions.append(p + off * d)
            approaches.append(a)
            labels.append(("offset", off))
        for tilt in tilts_deg:
            t = math.radians(tilt)
            positions.append(p)
            approaches.append(math.cos(t) * a + math.sin(t) * d)
            labels.append(("tilt", tilt))
    return GraspPoses.from_approach(np.asarray(positions), np.asarray(approaches)), labels


class Watch:
    """The planner's last choice and its labels (the model wrapped), and the grip's evaluations (the executor wrapped)."""

    def __init__(self, model, executor, gripper: str) -> None:
        self.model = model
        self.executor = executor
        self.gripper = gripper
        self.labels = self.view = self.scene = self.grasp = None
        self.touched: dict[int, float] = {}
        self.approaching = False
        self.world = None
        self.speeds: dict[int, float] = {}
        self.records: list[dict] = []

    # the planner's model
    def label(self, view, scene):
        labels = self.model.label(view, scene)
        self.labels, self.view, self.scene = labels, view, scene
        return labels

    def __getattr__(self, name):
        return getattr(self.model, name)

    def chose(self, grasp) -> None:
        self.grasp = grasp
        self.touched: dict[int, float] = {}  # object id -> the simulated time the arm first touched it
        self.approaching: bool | str = "chosen"
        bodies = self.world.bodies if self.world is not None else {}
        self.speeds = {oid: float(np.linalg.norm(b.body.linear_velocity)) for oid, b in bodies.items()}  # m/s, as the view was labelled

    def at_grip(self, world, pose) -> dict:
        """Evaluations at the planned and reached poses, on the labelled pile and the pile now."""
        from scipy.ndimage import distance_transform_edt

        import biggrasp.sim.executor as executor_module
        from biggrasp.grasps import GraspPoses
        from biggrasp.sim.executor import reached_pose

        labels, grasp = self.labels, self.grasp
        u, v = grasp.pixel
        mask = labels.mask
        index = int(np.count_nonzero(mask.reshape(-1)[: v * mask.shape[1] + u]))
        planned = labels.results.poses.take(np.array([index]))
        reached = pose if pose is not None else reached_pose(world.tcp_T())
        tcp = world.tcp_T()
        now = world.scene()
        model = self.executor.model
        bodies = world.bodies
        out: dict = {"pixel": [u, v], "object_id": grasp.object_id, "quality": grasp.quality}
        planned_tcp = tcp_of(grasp.point - grasp.depth_m * grasp.approach, grasp.approach)  # where the arm was sent
        # the pose the executor would evaluate had the arm reached its target exactly: the planned TCP (a pad's
        # gripping step S past O along the axis), the label's own pose being the pixel's surface point
        sent = GraspPoses(planned_tcp[:3, 3][None], planned.rotation.copy())
        for scene_name, scene in (("labelled", self.scene), ("now", now)):
            for pose_name, p, T in (("planned", planned, planned_tcp), ("sent", sent, planned_tcp), ("reached", reached, tcp)):
                # a TCP pose as the executor evaluates it (`AttachmentExecutor.grip`: the grasp's depth back along its axis)
                r = model.evaluate(scene, p if pose_name == "planned" else executor_module.grasp_point_pose(p, grasp.depth_m))
                ok, gap = holds_at(r, self.executor, T, bodies)
                out[f"{pose_name}@{scene_name}"] = {"seals": engages(r), "grips": ok, "gap_mm": 1e3 * gap, "force_n": float(r.force_n[0]),
                                                   "bits": seal_bits(r, self.gripper), "target": int(r.target[0])}
        # the reached TCP itself (where the executor evaluated a pad before it was told the grasp's depth)
        r = model.evaluate(now, reached)
        out["reached TCP@now"] = {"seals": engages(r), "grips": holds_at(r, self.executor, tcp, bodies)[0], "bits": seal_bits(r, self.gripper)}
        # the same positions and axes with the other pose's frame x (the ring's yaw about the axis)
        swapped = {"planned, reached yaw": GraspPoses(planned.position, reached.rotation.copy()),
                   "reached, label yaw": GraspPoses.from_approach(reached.position, reached.approach)}
        for name, p in swapped.items():
            r = model.evaluate(self.scene, p)
            out[name] = {"seals": engages(r), "bits": seal_bits(r, self.gripper)}
        x_label, x_reached = planned.rotation[0][:, 0], reached.rotation[0][:, 0]
        out["yaw_deg"] = math.degrees(math.atan2(float(np.dot(np.cross(x_label, x_reached), a_planned := planned.approach[0])), float(np.dot(x_label, x_reached))))
        label_sealed = float(labels.maps["sealed"][v, u]) > 0.5 if self.gripper == "suction" else None
        out["label_sealed"] = label_sealed
        out["label_holds"] = float(labels.maps["holds"][v, u]) > 0.5 if "holds" in labels.maps else None
        d = reached.position[0] - planned_tcp[:3, 3]
        a = planned.approach[0]
        out["error_along_mm"] = 1e3 * float(np.dot(d, a))
        out["error_across_mm"] = 1e3 * float(np.linalg.norm(d - np.dot(d, a) * a))
        out["error_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(reached.approach[0], a))))))
        if "holds" in labels.maps:
            region = (labels.maps["holds"] > 0.5) & (self.view.object_ids == grasp.object_id) & mask
            inside = distance_transform_edt(region)[v, u]
            depth = float(self.view.depth[v, u])
            fx = float(self.view.camera.K[0][0])
            out["inside_px"] = float(inside)
            out["inside_mm"] = 1e3 * float(inside) * depth / fx
        poses, kinds = perturbed(planned)
        r = model.evaluate(self.scene, poses)
        sealed = np.asarray(r.contact) & (np.asarray(r.target) >= 1) & (np.asarray(r.force_n) > 0.0)
        robust = {}
        for (kind, size), s in zip(kinds, sealed):
            robust.setdefault(f"{kind} {size:g}", []).append(bool(s))
        out["robust"] = {k: sum(s) / len(s) for k, s in robust.items()}
        return out


def watch_executor(executor, watch: Watch) -> None:
    """Wrap `executor`'s own `grip` (it stays the executor it is) so that it first records `Watch.at_grip`, and
    its `prepare` so that the world logs, every physics step, the objects the arm touches (contacts between a
    robot link and an object) since the planner's last choice."""
    grip, prepare = executor.grip, executor.prepare

    def watched_prepare(world) -> None:
        prepare(world)
        watch.world = world
        links = {link.entity for link in world.robot.links}
        system = world.world.physx_system

        def contacts() -> None:
            # only between a choice and its grip, from its second step on: the contacts PhysX reports before the
            # first step after an object was removed (picked, fallen off) still name its freed body, and reading
            # them crashes SAPIEN
            if not watch.approaching:
                return
            if watch.approaching == "chosen":
                watch.approaching = True
                return
            by_entity = {b.entity: oid for oid, b in world.bodies.items()}
            for contact in system.get_contacts():
                a, b = (body.entity for body in contact.bodies)
                for link, other in ((a, b), (b, a)):
                    if link in links and other in by_entity:
                        watch.touched.setdefault(by_entity[other], world.time_s)

        world.before_step.append(contacts)

    def watched_grip(world, pose, depth_m):
        watch.approaching = False
        record = watch.at_grip(world, pose)
        result = grip(world, pose, depth_m)
        record["reason"] = result.reason or "held"
        record["arm_touched"] = sorted(watch.touched)
        record["target_speed_mm_s"] = 1e3 * watch.speeds.get(record["object_id"], float("nan"))
        record["max_speed_mm_s"] = 1e3 * max(watch.speeds.values(), default=float("nan"))
        watch.records.append(record)
        return result

    executor.prepare, executor.grip = watched_prepare, watched_grip


class WatchedPlanner:
    def __init__(self, planner, watch: Watch) -> None:
        self._planner = planner
        self._watch = watch
        self.name = planner.name

    def choose(self, view, scene, model, executor, rng, exclude=None):
        choice = self._planner.choose(view, scene, model, executor, rng, exclude)
        if choice.grasp is not None:
            self._watch.chose(choice.grasp)
        return choice


def target_moves(states: list[dict], oid: int) -> dict:
    """How far object `oid` moved (mm, degrees) during each stage of an attempt up to the grip (its ``states``)."""
    poses = {s["stage"]: np.asarray(s["objects"][oid]) for s in states if oid in s["objects"]}
    out = {}
    for a, b in (("start", "pre-grasp"), ("pre-grasp", "approach")):
        if a in poses and b in poses:
            T, U = poses[a], poses[b]
            turn = math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(T[:3, :3].T @ U[:3, :3])) - 1.0) / 2.0))))
            out[b] = (1e3 * float(np.linalg.norm(U[:3, 3] - T[:3, 3])), turn)
    return out


def classify(r: dict) -> str:
    """The first of the module docstring's classes that explains a failed grip."""
    if not r["planned@labelled"]["seals"] or (r["label_sealed"] is not None and r["label_sealed"] != r["planned@labelled"]["seals"]):
        return "label/evaluate differ"
    if not r["sent@labelled"]["grips"]:
        return "the TCP target differs from the label's pose"
    if not r["sent@now"]["grips"]:
        return "pile moved, the arm touched it" if r.get("arm_touched") else "pile moved, the arm did not touch it"
    if not r["reached@now"]["seals"]:
        return "reached pose"
    if not r["reached@now"]["grips"]:
        return "gap"
    return "other"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gripper", default="suction")
    parser.add_argument("--planner", default="oracle")
    parser.add_argument("--objects", default="household")
    parser.add_argument("--layout", default="stacked")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write every grip's record here")
    parser.add_argument("--lip-frame", choices=("approach", "pose"), default="approach",
                        help="suction: the lip ring in the frame the approach sets (the model's) or in the pose's own frame, turned with the tool (as before)")
    parser.add_argument("--grip-at", choices=("label", "tcp"), default="label",
                        help="attachment executors: the model along the reached axis at the label's point (the grasp's depth back from the TCP) or at the TCP itself (as before)")
    args = parser.parse_args()
    if args.grip_at == "tcp":
        import biggrasp.sim.executor as executor_module

        executor_module.grasp_point_pose = lambda pose, depth_m: pose  # noqa: E731 - the executor as it was: the model at the TCP
    if args.lip_frame == "pose":
        import biggrasp.plugins.suction.model as cup_model

        cup_model.lip_frames = lambda poses: poses  # noqa: E731 - the model as it was: the ring turned with the frame's x axis

    from biggrasp.labelling import make_contact_model
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.sim.benchmark import PickBenchmarkConfig, check_benchmark, make_executor
    from biggrasp.sim.pick import PickConfig
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import declutter_round

    config = PickBenchmarkConfig.parse({"gripper": args.gripper, "planner": args.planner, "objects": args.objects, "layout": args.layout,
                                        "rounds": args.rounds, "seed": args.seed, "sample_s": None})
    registry, definition, spec = check_benchmark(config)
    pipeline = ScenePipeline(config.pipeline_config(), registry)
    records = []
    totals = Counter()
    t0 = time.perf_counter()
    for index in range(args.rounds):
        seed = args.seed + index
        scene = pipeline.scene(seed)
        executor = make_executor(definition, spec)
        watch = Watch(make_contact_model(definition, spec, config.device), executor, args.gripper)
        planner = WatchedPlanner(make_planner(config.planner, config.gripper, registry), watch)
        watch_executor(executor, watch)
        result = declutter_round(pipeline, scene, watch, executor, planner, seed, PickConfig(sample_s=None))
        totals.update({"attempts": len(result.attempts), "successes": result.successes, "removed": result.removed, "objects": result.objects})
        totals.update(a.result.reason for a in result.attempts)
        gripped = [a.result for a in result.attempts if a.result.grip is not None]
        for record, attempt in zip(watch.records, gripped, strict=True):
            record["round"] = index
            record["moved"] = target_moves(attempt.states, record["object_id"])
            records.append(record)
        print(f"round {index}: {result.successes}/{len(result.attempts)} {Counter(a.result.reason for a in result.attempts)}", flush=True)
    fails = [r for r in records if r["reason"] == "no seal"]
    print(f"\n{args.gripper}/{args.planner} {args.objects} {args.layout}, {args.rounds} rounds, lip frame {args.lip_frame}, grip at {args.grip_at}: {len(records)} grips, "
          f"{sum(r['reason'] == 'held' for r in records)} held, {len(fails)} no seal "
          f"({time.perf_counter() - t0:.0f} s)")
    print("totals:", dict(totals))
    classes = Counter(classify(r) for r in fails)
    print("classes:", dict(classes))
    print("of which the model at the reached TCP itself (not moved back by the grasp's depth) grips:",
          dict(Counter(classify(r) for r in fails if r["reached TCP@now"]["grips"])))
    keys = ("error_along_mm", "error_across_mm", "error_deg")
    for group, rows in (("no seal", fails), ("held", [r for r in records if r["reason"] == "held"])):
        if rows:
            print(f"{group}: " + ", ".join(f"{k} median {np.median([r[k] for r in rows]):.3f} max {np.max([r[k] for r in rows]):.3f}" for k in keys))
            if "inside_px" in rows[0]:
                inside = np.array([r["inside_px"] for r in rows])
                print(f"  inside the holding region: median {np.median(inside):.1f} px, {np.mean(inside <= 1.0):.0%} on its edge (1 px), "
                      f"{np.mean(inside <= 3.0):.0%} within 3 px")
            for k in rows[0]["robust"]:
                print(f"  still sealed {k}: mean {np.mean([r['robust'][k] for r in rows]):.2f}", end="")
            print()
    print("\nround pixel cls | err along/across mm, deg | planned@lab sent@lab planned@now reached@lab reached@now (bits, gap mm, grips, target) | inside px/mm | robust")
    for r in fails:
        cells = " | ".join(f"{r[k]['bits']} {r[k]['gap_mm']:.1f} {'T' if r[k]['grips'] else 'F'}{r[k]['target']}" for k in ("planned@labelled", "sent@labelled", "planned@now", "reached@labelled", "reached@now"))
        rob = " ".join(f"{k}:{v:.2f}" for k, v in r["robust"].items())
        cells += f" | at the reached TCP itself: {r['reached TCP@now']['bits']} {'T' if r['reached TCP@now']['grips'] else 'F'}"
        moved = " ".join(f"{k}:{d:.1f}mm/{t:.1f}deg" for k, (d, t) in r["moved"].items()) + f" arm touched {r['arm_touched']}, speeds at labelling: target {r['target_speed_mm_s']:.1f}, max {r['max_speed_mm_s']:.1f} mm/s"
        yaw = f"yaw {r['yaw_deg']:.1f}: planned pos/reached yaw {r['planned, reached yaw']['bits']}, reached pos/label yaw {r['reached, label yaw']['bits']}"
        print(f"{r['round']} {r['pixel']} {classify(r)} [{moved}] {yaw} | {r['error_along_mm']:.2f}/{r['error_across_mm']:.2f}, {r['error_deg']:.2f} | {cells} | "
              f"{r.get('inside_px', float('nan')):.1f}/{r.get('inside_mm', float('nan')):.1f} | {rob}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(records, f, indent=1)


if __name__ == "__main__":
    main()
