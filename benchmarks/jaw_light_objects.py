"""Do the jaw's simulated fingers end inside light objects? Counts on label grasps of light built-in objects.

Each case is one built-in object (name, scale, resting pose) alone at the table's centre at the object set's
uniform density. Its grasps are the jaw model's own at the surface point above its mass centre, one per yaw
(the model's 18 yaws, every `--yaw-step`-th kept), those the model finds graspable; each is picked once on a
fresh world (`biggrasp.sim.pick_once`) with the default `JawExecutor` or with `--finger` overrides of its
`FingerConfig`. After the grip, and every 25 steps of the lift and the hold, the fingers and the object are
compared on the true meshes (trimesh):

- penetration: the deepest point of either in the other: object surface points inside a finger box (depth to
  the box's nearest face) and finger-box surface points inside the object mesh (signed distance);
- outside the gap: the object's mass centre, in the fingers' path (within the fingers' width and depth), lies
  beyond a finger's inner face by more than 1 mm.

A grasp is counted "inside" when the penetration exceeds 1 mm or the object is outside the gap, at the grip
or later while it is held. Prints one line per grasp with `--verbose`, the counts per object and in all, and
the wall seconds of physics.

    python benchmarks/jaw_light_objects.py [--objects wrench:0.5,marker:0.5,...] [--finger '{"key": value}']
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

# Built-in objects under about a gram at the set's 500 kg/m^3 (scale 0.2-0.25, below the set's smallest 0.5), and
# the lightest of the default scales (wrench, marker and clamp at 0.5: 1.3-2.4 g).
DEFAULT_OBJECTS = "wrench:0.25,marker:0.25,clamp:0.25,spatula:0.25,screwdriver:0.25,cup:0.25,wedge:0.25,pyramid:0.25,torus:0.25,soap_bar:0.25,ball:0.2,cube:0.2,wrench:0.5,marker:0.5,clamp:0.5"
PENETRATION_LIMIT_M = 0.001
GAP_TOLERANCE_M = 0.001


def finger_frames(fingers) -> list[np.ndarray]:
    from biggrasp.plugins.jaw.executor import _entity_T

    return [_entity_T(e) for e in fingers.entities]


def measure(world, fingers, spec, oid: int, samples: np.ndarray, box_samples: np.ndarray) -> dict:
    """Penetration (m) between the fingers and object `oid`, and whether the object is outside the gap."""
    import trimesh

    body = world.bodies[oid]
    T = body.T()
    half = np.array([spec.finger_thickness_m, spec.finger_width_m, spec.finger_depth_m]) / 2.0
    mesh = body.model.mesh
    points = samples @ T[:3, :3].T + T[:3, 3]
    deepest = 0.0
    frames = finger_frames(fingers)
    for F in frames:
        local = (points - F[:3, 3]) @ F[:3, :3]
        depth = np.min(half - np.abs(local), axis=1)
        deepest = max(deepest, float(depth.max(initial=0.0)))
        # finger surface points inside the object (object frame)
        world_box = box_samples @ F[:3, :3].T + F[:3, 3]
        in_object = (world_box - T[:3, 3]) @ T[:3, :3]
        near = np.all(np.abs(in_object - mesh.bounds.mean(axis=0)) <= (mesh.extents / 2.0 + 1e-3), axis=1)
        if near.any():
            inside = trimesh.proximity.signed_distance(mesh, in_object[near])
            deepest = max(deepest, float(np.max(inside, initial=0.0)))
    tcp = world.tcp_T()
    inv = np.linalg.inv(tcp)
    com = (inv @ np.r_[body.centre_of_mass(T), 1.0])[:3]
    faces = [float((inv @ F)[0, 3]) for F in frames]
    inner_plus, inner_minus = faces[0] - spec.finger_thickness_m / 2.0, faces[1] + spec.finger_thickness_m / 2.0
    in_path = abs(com[1]) < spec.finger_width_m / 2.0 and -spec.finger_depth_m <= com[2] <= 0.0
    outside = in_path and (com[0] > inner_plus + GAP_TOLERANCE_M or com[0] < inner_minus - GAP_TOLERANCE_M)
    return {"penetration_m": deepest, "outside_gap": bool(outside), "opening_m": inner_plus - inner_minus}


def probing_executor(spec, finger_config, oid: int, samples, box_samples):
    from biggrasp.plugins.jaw.executor import JawExecutor

    class Probe(JawExecutor):
        def prepare(self, world) -> None:
            super().prepare(world)
            squeeze = self.fingers.squeeze

            def measured_squeeze() -> None:  # where the fingers stand when the squeeze begins
                self.at_stall = measure(world, self.fingers, self.spec, oid, samples, box_samples) if oid in world.bodies else None
                squeeze()

            self.fingers.squeeze = measured_squeeze

        def grip(self, world, pose, depth_m):
            self.at_stall = None
            grip = super().grip(world, pose, depth_m)
            self.at_grip = measure(world, self.fingers, self.spec, oid, samples, box_samples)
            self.worst = dict(self.at_grip)
            self.steps = 0
            return grip

        def holding(self, world, grip) -> bool:
            self.steps += 1
            if self.steps % 25 == 0 and oid in world.bodies:
                m = measure(world, self.fingers, self.spec, oid, samples, box_samples)
                self.worst["penetration_m"] = max(self.worst["penetration_m"], m["penetration_m"])
                self.worst["outside_gap"] = self.worst["outside_gap"] or m["outside_gap"]
            return super().holding(world, grip)

    return Probe(spec, finger_config)


def cases(objects: str, poses: int):
    for item in objects.split(","):
        name, _, scale = item.partition(":")
        for pose in range(poses):
            yield name, float(scale or 0.5), pose


def run(args) -> dict:
    import trimesh

    from biggrasp.grasps import GraspPoses
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.plugins.jaw.executor import FingerConfig
    from biggrasp.plugins.jaw.model import JawContactModel
    from biggrasp.plugins.jaw.rules import yaw_angles
    from biggrasp.plugins.jaw.spec import JawSpec
    from biggrasp.render.heightfield import surface_above
    from biggrasp.render.raycast import MeshBank
    from biggrasp.sim import pick_once
    from biggrasp.sim.scenes import builtin_objects_scene

    spec = JawSpec()
    finger = FingerConfig.parse(json.loads(args.finger)) if args.finger else FingerConfig()
    model = JawContactModel(spec)
    bank = MeshBank("cpu")
    box = trimesh.creation.box(extents=(spec.finger_thickness_m, spec.finger_width_m, spec.finger_depth_m))
    box_samples = np.concatenate([box.vertices, trimesh.sample.sample_surface_even(box, 600, seed=1)[0]])
    totals = {"grasps": 0, "inside": 0, "inside_at_grip": 0, "reasons": {}}
    per_object = []
    physics_s = 0.0
    t0 = time.perf_counter()
    seen = set()
    for name, scale, pose in cases(args.objects, args.poses):
        scene, objects = builtin_objects_scene([(name, (0.0, 0.0))], scale=scale, density_kg_m3=args.density, pose_index=pose)
        model_obj = scene.models[0]
        if pose >= len(model_obj.stable_poses) or (name, scale, pose) in seen:
            continue
        seen.add((name, scale, pose))
        parts = lambda m, objects=objects: collision_parts(objects, m, DecompositionConfig())  # noqa: E731
        samples = np.concatenate([model_obj.mesh.vertices, trimesh.sample.sample_surface_even(model_obj.mesh, 1500, seed=2)[0]])
        centre = np.asarray(scene.document.objects[0].centre_of_mass_m)
        _, point, owner = surface_above(scene.geometry(bank), centre[:2], spec.field_margin_m, spec.heightfield_cell_m)
        yaws = yaw_angles(spec.angles)[:: args.yaw_step]
        poses_ = GraspPoses.from_approach(np.repeat(point, len(yaws), axis=0), np.tile([0.0, 0.0, 1.0], (len(yaws), 1)), yaws)
        results = model.evaluate(scene, poses_)
        row = {"object": name, "scale": scale, "pose": pose, "mass_g": 1000 * model_obj.mass_kg, "grasps": 0, "inside": 0, "inside_at_grip": 0, "reasons": {}}
        for i in np.nonzero(results.contact)[0]:
            executor = probing_executor(spec, finger, 1, samples, box_samples)
            grasp = executor.grasp(results, int(i))
            result = pick_once(scene, grasp, executor, parts)
            physics_s += result.timings.get("physics", 0.0)
            at = getattr(executor, "at_grip", None)
            worst = getattr(executor, "worst", None)
            inside_grip = at is not None and (at["penetration_m"] > PENETRATION_LIMIT_M or at["outside_gap"])
            inside = worst is not None and (worst["penetration_m"] > PENETRATION_LIMIT_M or worst["outside_gap"])
            row["grasps"] += 1
            row["inside"] += int(inside)
            row["inside_at_grip"] += int(inside_grip)
            row["reasons"][result.reason] = row["reasons"].get(result.reason, 0) + 1
            if inside:
                key = f"inside: {result.reason}"
                row["reasons"][key] = row["reasons"].get(key, 0) + 1
            if args.verbose:
                stall = executor.at_stall
                print(f"  {name}:{scale} pose {pose} yaw {np.degrees(yaws[i]):5.1f}: {result.reason:22s} stall pen {1000 * (stall or {}).get('penetration_m', float('nan')):6.2f} mm grip pen {1000 * (at or {}).get('penetration_m', float('nan')):6.2f} mm"
                      f" outside {(at or {}).get('outside_gap')} opening {1000 * (at or {}).get('opening_m', float('nan')):6.2f} mm | worst pen {1000 * (worst or {}).get('penetration_m', float('nan')):6.2f} mm"
                      f" outside {(worst or {}).get('outside_gap')}", flush=True)
        per_object.append(row)
        print(f"{name}:{scale} pose {pose} ({row['mass_g']:.2f} g): {row['inside']} of {row['grasps']} inside ({row['inside_at_grip']} at the grip); {row['reasons']}", flush=True)
        for key in ("grasps", "inside", "inside_at_grip"):
            totals[key] += row[key]
        for k, v in row["reasons"].items():
            totals["reasons"][k] = totals["reasons"].get(k, 0) + v
    totals["wall_s"] = time.perf_counter() - t0
    totals["physics_s"] = physics_s
    return {"finger": finger.model_dump(mode="json"), "totals": totals, "objects": per_object}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default=DEFAULT_OBJECTS, help="name:scale,... of built-in objects")
    parser.add_argument("--poses", type=int, default=2, help="resting poses per object (most probable first)")
    parser.add_argument("--yaw-step", type=int, default=3, help="keep every n-th of the model's yaws (3: 6 of 18)")
    parser.add_argument("--density", type=float, default=500.0, help="uniform density, kg/m^3 (the object set's default)")
    parser.add_argument("--finger", default="", help="FingerConfig overrides as JSON")
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--json", default="", help="write the results here")
    args = parser.parse_args()
    out = run(args)
    t = out["totals"]
    print(f"total: {t['inside']} of {t['grasps']} grasps end with a finger inside the object ({t['inside_at_grip']} at the grip); "
          f"outcomes {t['reasons']}; physics {t['physics_s']:.1f} s, wall {t['wall_s']:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
