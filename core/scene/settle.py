"""Settling a dropped pile with rigid-body physics (PhysX through SAPIEN 3, on the CPU).

The height-field drop (`scene.clutter`) puts every object just above its support without overlap, and
checks that its mass centre lies over its contacts. That does not make the pile stand: supports roll
or tip under their load, objects slide down slopes. Here every object becomes a dynamic PhysX body
(convex collision pieces from `objects.collision`, mass, mass centre and inertia of the true mesh with
the object set's uniform density) on a static table box of the scene's size, and the pile is
simulated, all at once, until every body is at rest or a time limit passes:

- at rest = over a window of `rest_duration_s` of simulated time, every body's mass centre moved less
  than `rest_linear_speed_m_s` x the window and it turned less than `rest_angular_speed_rad_s` x the
  window (mean speeds; contact jitter makes instantaneous speeds useless as a test); windows follow each
  other until one passes;
- an object whose mass centre leaves the table square (or drops below its top) has left the table and
  is removed at once; once the pile is at rest, an object whose mesh still reaches over the table's
  edge is removed too, and the rest simulated again until at rest.

The settled poses replace the drop poses. Objects are renumbered 1..N in the order (layer, drop id),
and `supported_by` and `layer` are recomputed from the contacts PhysX reports after one more step with
every body awake: B supports A when B's contact impulses push A upwards (by at least
`SUPPORT_WEIGHT_SHARE` of A's weight) and B's mass centre is lower than A's; 0 is the table.

PhysX on the CPU with one thread is deterministic: the same document and config give the same settled
document, bit for bit, on the same machine (tested).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.objects.collision import DecompositionConfig, import_sapien, physx_shapes
from biggrasp.objects.model import ObjectModel
from biggrasp.scene.document import PlacedObject, RemovedObject, SceneDocument, SettleRecord, Settling
from biggrasp.scene.scene import Scene

ENGINE = "physx"
TABLE_THICKNESS_M = 0.05
SUPPORT_WEIGHT_SHARE = 0.01  # a contact whose upward impulse carries less than 1 % of the weight is not a support
OFF_TABLE_BELOW_M = 0.0  # a mass centre below the table top has fallen off


class SettleConfig(Config):
    """Physics of the settle stage: materials, solver, rest test and limits (SI units)."""

    engine: Literal["physx", "none"] = Field("physx", description="'physx' settles the dropped pile; 'none' keeps the drop poses")
    # Dry wood, cardboard and plastics on each other: 0.3-0.6 static (engineering friction tables, e.g.
    # the Engineering ToolBox list); 0.6 is the upper end and what the pile check of the issue used.
    friction: float = Field(0.6, ge=0.0, le=2.0, description="Coulomb friction, static = dynamic, every pair and the table")
    # Household objects dropped a few millimetres barely bounce; PhysX also ignores restitution below its
    # bounce threshold (2 m/s), far above settling speeds.
    restitution: float = Field(0.0, ge=0.0, le=1.0, description="coefficient of restitution")
    timestep_s: float = Field(1.0 / 250.0, gt=1.0e-4, le=0.02, description="PhysX step, seconds")
    # TGS solver; PhysX's default is 4 position iterations, SAPIEN's 10; 4 and 16 were slower to come to rest and
    # less still, and dt 1/500 s took 2.6 times as long (docs/scenes.md, the sweep).
    solver_position_iterations: int = Field(8, ge=1, le=64, description="TGS position iterations per step")
    solver_velocity_iterations: int = Field(1, ge=0, le=64, description="TGS velocity iterations per step")
    # 2 mm settles faster but leaves piles less still when simulated again (docs/scenes.md, the sweep).
    contact_offset_m: float = Field(0.004, gt=0.0, le=0.05, description="PhysX makes contacts for shapes closer than this, metres")
    # Keeps shapes this far apart at rest (each shape's offset counts, so objects rest 0.2 mm apart and 0.1 mm
    # above the table), like the drop's 0.2 mm clearance: the solver's residual penetration stays inside it.
    rest_offset_m: float = Field(1.0e-4, ge=0.0, le=0.002, description="gap each object shape keeps at rest, metres")
    # A convex piece may fill a concavity of its mesh (CoACD's threshold lets pieces bulge by up to 10 % of
    # the object's size), so an object dropped there starts overlapping it; SAPIEN's default push-out speed is
    # unlimited (1e32 m/s) and threw such objects off the table. At 1 m/s 94 instead of 81 of 155 household
    # objects of 10 scenes stayed; at 0.2 m/s objects sank up to 10 mm into each other faster than they
    # were pushed out (1 m/s: at most 0.85 mm over 12 built-in scenes).
    max_depenetration_speed_m_s: float = Field(1.0, gt=0.0, le=100.0, description="fastest PhysX pushes overlapping shapes apart, m/s")
    # PhysX's default (0.05 1/s); it also stands in for the rolling resistance PhysX does not model.
    angular_damping_per_s: float = Field(0.05, ge=0.0, le=10.0, description="angular velocity damping, 1/s")
    # PhysX puts a body to sleep when its mass-normalised kinetic energy stays below this (m^2/s^2) for
    # about 0.4 s: 1e-5 is a speed of 4.5 mm/s (PhysX's default 5e-3 is 0.1 m/s). 2e-4 (20 mm/s) is faster but
    # freezes slow slides: with a 2 mm contact offset 18.9 % of household objects then moved with friction 0.5.
    sleep_threshold_m2_s2: float = Field(1.0e-5, gt=0.0, le=0.1, description="PhysX sleep threshold, m^2/s^2")
    # 2.5 mm/s is 5 mm in 2 s, the motion the check calls "moved".
    rest_linear_speed_m_s: float = Field(0.0025, gt=0.0, le=1.0, description="mean speed of the mass centre over the window below which a body is at rest, m/s")
    rest_angular_speed_rad_s: float = Field(0.05, gt=0.0, le=10.0, description="... and mean turning speed, rad/s")
    rest_duration_s: float = Field(0.25, gt=0.0, le=5.0, description="the rest test's window of simulated time, seconds")
    max_duration_s: float = Field(3.0, gt=0.0, le=60.0, description="simulated-time limit, seconds")
    check_every_steps: int = Field(5, ge=1, le=100, description="rest and off-table tests every this many steps")
    decomposition: DecompositionConfig = Field(default_factory=DecompositionConfig)


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _sapien_pose(T: np.ndarray):
    sapien = import_sapien()
    return sapien.Pose(np.asarray(T[:3, 3], dtype=np.float32), _quat_wxyz(T[:3, :3]).astype(np.float32))


def _matrix(pose) -> np.ndarray:
    """(4, 4) float64 rigid transform of a SAPIEN pose (float32 position, quaternion w x y z, normalised here).

    Written out rather than through SciPy's `Rotation`, whose per-call overhead was a quarter of the
    settle stage's time (it is called for every body at every rest and off-table test)."""
    w, x, y, z = (float(v) for v in pose.q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    px, py, pz = (float(v) for v in pose.p)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y), px],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x), py],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y), pz],
        [0.0, 0.0, 0.0, 1.0],
    ])


def principal_inertia(model: ObjectModel) -> tuple[np.ndarray, np.ndarray]:
    """(principal moments (3,) kg m^2, (3, 3) rotation whose columns are the principal axes in the object
    frame) of the model's mesh with its uniform density, about its mass centre."""
    mesh = model.mesh.copy()
    mesh.density = model.density_kg_m3
    moments, axes = np.linalg.eigh(np.asarray(mesh.moment_inertia, dtype=np.float64))
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


Inertia = tuple[np.ndarray, np.ndarray]  # (principal moments (3,), principal axes (3, 3)), as `principal_inertia` gives


class _Body:
    """One object of the pile in the simulation; `inertia` is the model's `principal_inertia` (computed here
    when not given: callers that build many bodies of one model pass it memoised)."""

    def __init__(self, system_scene, obj: PlacedObject, model: ObjectModel, parts: tuple[np.ndarray, ...], material, config: SettleConfig,
                 inertia: Inertia | None = None):
        sapien = import_sapien()
        physx = sapien.physx
        self.obj, self.model = obj, model
        body = physx.PhysxRigidDynamicComponent()
        for shape in physx_shapes(parts, material, contact_offset_m=config.contact_offset_m, rest_offset_m=config.rest_offset_m):
            body.attach(shape)
        moments, axes = principal_inertia(model) if inertia is None else inertia
        body.mass = float(model.mass_kg)
        body.cmass_local_pose = sapien.Pose(np.asarray(model.centre_of_mass, dtype=np.float32), _quat_wxyz(axes).astype(np.float32))
        body.inertia = moments.astype(np.float32)
        body.angular_damping = config.angular_damping_per_s
        body.linear_damping = 0.0
        body.max_depenetration_velocity = config.max_depenetration_speed_m_s
        body.sleep_threshold = config.sleep_threshold_m2_s2
        body.solver_position_iterations = config.solver_position_iterations
        body.solver_velocity_iterations = config.solver_velocity_iterations
        entity = sapien.Entity()
        entity.name = f"object {obj.id}"
        entity.add_component(body)
        entity.set_pose(_sapien_pose(obj.T))
        system_scene.add_entity(entity)
        self.body, self.entity = body, entity
        self.start_T = obj.T

    def T(self) -> np.ndarray:
        return _matrix(self.entity.get_pose())

    def centre_of_mass(self, T: np.ndarray | None = None) -> np.ndarray:
        T = self.T() if T is None else T
        return T[:3, :3] @ self.model.centre_of_mass + T[:3, 3]

    def mark(self) -> None:
        """Remember the current pose as the start of a rest window."""
        self.mark_T = self.T()

    def rested(self, config: SettleConfig, window_s: float) -> bool:
        """Since `mark`, moved less than the rest speeds allow over `window_s` seconds."""
        T = self.T()
        moved = float(np.linalg.norm(self.centre_of_mass(T) - self.centre_of_mass(self.mark_T)))
        return moved < config.rest_linear_speed_m_s * window_s and _angle(T, self.mark_T) < config.rest_angular_speed_rad_s * window_s


class _PileState:
    """Where the live bodies are, all at once: (N, 3) mass centres and (N, 3, 3) rotations, float64, world
    frame, from one pose read per body. The element-wise arithmetic is `_matrix`'s and `_Body.centre_of_mass`'s;
    the rest and off-table tests run on these arrays instead of per-body matrices (they were a fifth of the
    settle stage's time, mostly Python overhead)."""

    def __init__(self, bodies: list[_Body]) -> None:
        if not bodies:
            self.com, self.R = np.zeros((0, 3)), np.zeros((0, 3, 3))
            return
        poses = [b.entity.get_pose() for b in bodies]
        p = np.array([pose.p for pose in poses], dtype=np.float64)
        q = np.array([pose.q for pose in poses], dtype=np.float64)
        n = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3])
        w, x, y, z = (q[:, k] / n for k in range(4))
        R = np.empty((len(bodies), 3, 3))
        R[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
        R[:, 0, 1] = 2.0 * (x * y - w * z)
        R[:, 0, 2] = 2.0 * (x * z + w * y)
        R[:, 1, 0] = 2.0 * (x * y + w * z)
        R[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
        R[:, 1, 2] = 2.0 * (y * z - w * x)
        R[:, 2, 0] = 2.0 * (x * z - w * y)
        R[:, 2, 1] = 2.0 * (y * z + w * x)
        R[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
        c = np.array([b.model.centre_of_mass for b in bodies], dtype=np.float64)
        self.com = np.matmul(R, c[:, :, None])[:, :, 0] + p
        self.R = R

    def off_table(self, half: float) -> np.ndarray:
        """(N,) bool: mass centre off the table square or below its top (`_off_table`)."""
        com = self.com
        return (np.abs(com[:, 0]) > half) | (np.abs(com[:, 1]) > half) | (com[:, 2] < OFF_TABLE_BELOW_M)

    def rested(self, mark: "_PileState", config: SettleConfig, window_s: float) -> np.ndarray:
        """(N,) bool: each body moved and turned less than the rest speeds allow over `window_s` seconds since
        `mark` (a state of the same bodies), as `_Body.rested`."""
        moved = np.linalg.norm(self.com - mark.com, axis=1)
        cos = (np.einsum("nij,nij->n", self.R, mark.R) - 1.0) / 2.0  # trace(R R_mark^T)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        return (moved < config.rest_linear_speed_m_s * window_s) & (angle < config.rest_angular_speed_rad_s * window_s)

    def subset(self, keep: np.ndarray) -> "_PileState":
        """The state of the bodies where `keep` (N,) bool is True, in order."""
        part = object.__new__(_PileState)
        part.com, part.R = self.com[keep], self.R[keep]
        return part


def _physx_scene(table_size_m: float, config: SettleConfig, material):
    """A SAPIEN scene of one single-threaded PhysX CPU system with the static table (top face at z = 0)."""
    sapien = import_sapien()
    physx = sapien.physx

    previous = physx.get_scene_config()
    # The CPU system takes its settings from SAPIEN's process-wide default when it is made; set, then restore.
    physx.set_scene_config(gravity=np.array([0.0, 0.0, -9.81], dtype=np.float32), bounce_threshold=2.0, enable_pcm=True, enable_tgs=True,
                           enable_ccd=False, enable_enhanced_determinism=False, enable_friction_every_iteration=True, cpu_workers=0)
    try:
        scene = sapien.Scene([physx.PhysxCpuSystem()])
    finally:
        physx.set_scene_config(previous)
    scene.set_timestep(config.timestep_s)
    half = table_size_m / 2.0
    table = physx.PhysxRigidStaticComponent()
    box = physx.PhysxCollisionShapeBox(np.array([half, half, TABLE_THICKNESS_M / 2.0], dtype=np.float32), material)
    box.local_pose = sapien.Pose([0.0, 0.0, -TABLE_THICKNESS_M / 2.0])
    box.contact_offset = config.contact_offset_m
    box.rest_offset = 0.0
    table.attach(box)
    entity = sapien.Entity()
    entity.name = "table"
    entity.add_component(table)
    scene.add_entity(entity)
    return scene


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two (4, 4) poses, radians."""
    turn = a[:3, :3] @ b[:3, :3].T
    return math.acos(max(-1.0, min(1.0, (float(np.trace(turn)) - 1.0) / 2.0)))


def _off_table(com: np.ndarray, half: float) -> bool:
    return bool(abs(com[0]) > half or abs(com[1]) > half or com[2] < OFF_TABLE_BELOW_M)


def _overhangs(body: _Body, half: float) -> bool:
    T = body.T()
    xy = body.model.vertices @ T[:2, :3].T + T[:2, 3]
    return bool(np.abs(xy).max() > half)


def settle_scene(scene: Scene, config: SettleConfig, parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]],
                 inertia_of: Callable[[ObjectModel], Inertia] = principal_inertia) -> Scene:
    """Simulate the dropped pile of `scene` until it is at rest; the settled scene.

    Parameters
    ----------
    scene : a dropped scene (poses from the generator, ids 1..N in document order).
    config : physics settings; ``config.engine`` must be ``"physx"``.
    parts_of : model -> its convex collision pieces, (V_i, 3) float64 vertices in metres, object frame
        (`objects.collision.collision_parts`).
    inertia_of : model -> its `principal_inertia` (a memoised one saves recomputing it for every body).

    Returns
    -------
    A new `Scene`: kept objects with settled poses and mass centres, renumbered 1..N by (layer, drop id),
    each with its `settling` (drop id, displacement of the mass centre, rotation); the document's
    `settle` record names the engine, its version and parameters, the simulated time, whether every body
    came to rest, and the removed objects.
    """
    sapien = import_sapien()
    physx = sapien.physx
    if config.engine != ENGINE:
        raise ValueError(f"settle_scene runs the {ENGINE!r} engine; config.engine is {config.engine!r}")
    document = scene.document
    half = document.table_size_m / 2.0
    material = physx.PhysxMaterial(config.friction, config.friction, config.restitution)
    world = _physx_scene(document.table_size_m, config, material)
    bodies = [_Body(world, obj, model, parts_of(model), material, config, inertia_of(model)) for obj, model in zip(document.objects, scene.models)]
    live = list(bodies)
    removed: list[RemovedObject] = []
    max_steps = max(1, math.ceil(config.max_duration_s / config.timestep_s - 1e-9))
    window_steps = max(1, math.ceil(config.rest_duration_s / config.timestep_s - 1e-9))
    steps = window_start = 0
    at_rest = False
    mark = _PileState(live)  # the live bodies at the start of the rest window

    def remove(gone: list[_Body], reason: str) -> None:
        """Take `gone` out of the world and of `live` (and `mark`), in `live`'s order."""
        nonlocal mark
        if not gone:
            return
        drop = {id(b) for b in gone}
        mark = mark.subset(np.array([id(b) not in drop for b in live], dtype=bool))
        for body in [b for b in live if id(b) in drop]:
            world.remove_entity(body.entity)
            removed.append(RemovedObject(drop_id=body.obj.id, name=body.obj.name, reason=reason, time_s=steps * config.timestep_s))
        live[:] = [b for b in live if id(b) not in drop]

    while steps < max_steps:
        world.step()
        steps += 1
        window_end = steps - window_start >= window_steps
        if not (window_end or steps % config.check_every_steps == 0 or steps == max_steps):
            continue
        state = _PileState(live)
        if steps % config.check_every_steps == 0 or steps == max_steps:
            off = state.off_table(half)
            if off.any():
                remove([b for b, o in zip(live, off) if o], "left the table")
                state = state.subset(~off)
        if not window_end:
            continue
        window_s = (steps - window_start) * config.timestep_s
        if state.rested(mark, config, window_s).all():
            hanging = [b for b in live if _overhangs(b, half)]
            remove(hanging, "reaches over the table edge at rest")
            if not hanging:
                at_rest = True
                break
            for body in live:
                body.body.wake_up()
            state = _PileState(live)
        window_start = steps
        mark = state
    if not at_rest:
        remove([b for b in live if _overhangs(b, half)], "reaches over the table edge at the time limit")
    window_s = max(steps - window_start, 1) * config.timestep_s
    moving = int((~_PileState(live).rested(mark, config, window_s)).sum())
    # One more step with every body awake, so that PhysX reports every resting contact and its impulse.
    for body in live:
        body.body.wake_up()
    world.step()
    poses = {id(b): b.T() for b in live}
    supports = _supports(world, live, poses)
    layers = _layers(live, supports, poses)
    order = sorted(live, key=lambda b: (layers[id(b)], b.obj.id))
    new_id = {id(b): i + 1 for i, b in enumerate(order)}
    placed = []
    for body in order:
        T = poses[id(body)]
        com = body.centre_of_mass(T)
        start = body.start_T
        angle = _angle(T, start)
        displacement = float(np.linalg.norm(com - (start[:3, :3] @ body.model.centre_of_mass + start[:3, 3])))
        placed.append(
            body.obj.model_copy(
                update={
                    "id": new_id[id(body)],
                    "pose": T.tolist(),
                    "centre_of_mass_m": com.tolist(),
                    "layer": layers[id(body)],
                    "supported_by": sorted(0 if s is None else new_id[id(s)] for s in supports[id(body)]),
                    "settling": Settling(drop_id=body.obj.id, displacement_m=displacement, rotation_rad=angle),
                }
            )
        )
    record = SettleRecord(
        engine=ENGINE,
        engine_version=f"sapien {sapien.__version__}, PhysX CPU ({physx.version()})",
        parameters=config.model_dump(mode="json"),
        simulated_s=steps * config.timestep_s,
        steps=steps,
        at_rest=at_rest,
        moving=moving,
        removed=removed,
    )
    keep = {b.obj.id: b.model for b in order}
    settled = document.model_copy(update={"objects": placed, "settle": record})
    settled = SceneDocument.model_validate(settled.model_dump())
    return Scene(document=settled, models=tuple(keep[o.settling.drop_id] for o in settled.objects))


def _supports(world, live: list[_Body], poses: dict[int, np.ndarray]) -> dict[int, list]:
    """id(body) -> the bodies (None = table) whose contacts push it upwards with at least
    `SUPPORT_WEIGHT_SHARE` of its weight during the last step, lower mass centres only."""
    by_component = {b.body: b for b in live}
    timestep = world.timestep
    lift: dict[tuple[int, int], float] = {}
    pairs: dict[tuple[int, int], tuple] = {}
    for contact in world.get_contacts():
        a, b = contact.bodies
        impulse_z = float(sum(p.impulse[2] for p in contact.points))  # on bodies[0], along normals from bodies[1]
        for this, other, sign in ((a, b, 1.0), (b, a, -1.0)):
            body = by_component.get(this)
            if body is None:
                continue
            support = by_component.get(other)
            key = (id(body), id(support))
            lift[key] = lift.get(key, 0.0) + sign * impulse_z
            pairs[key] = (body, support)
    result: dict[int, list] = {id(b): [] for b in live}
    for key, (body, support) in pairs.items():
        weight_impulse = body.model.mass_kg * 9.81 * timestep
        if lift[key] < SUPPORT_WEIGHT_SHARE * weight_impulse:
            continue
        if support is not None and support.centre_of_mass(poses[id(support)])[2] >= body.centre_of_mass(poses[id(body)])[2]:
            continue
        result[id(body)].append(support)
    return result


def _layers(live: list[_Body], supports: dict[int, list], poses: dict[int, np.ndarray]) -> dict[int, int]:
    """id(body) -> 1 + the highest layer among its supports (table 0); a body without supports is layer 1.

    Supports have lower mass centres, so taking bodies from the lowest mass centre up sees every
    support's layer before the bodies it carries."""
    layers: dict[int, int] = {}
    for body in sorted(live, key=lambda b: (b.centre_of_mass(poses[id(b)])[2], b.obj.id)):
        layers[id(body)] = 1 + max((0 if s is None else layers[id(s)] for s in supports[id(body)]), default=0)
    return layers


def resimulate(scene: Scene, config: SettleConfig, parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]], duration_s: float,
               inertia_of: Callable[[ObjectModel], Inertia] = principal_inertia) -> dict[str, np.ndarray]:
    """Simulate `scene` as it is for `duration_s` seconds, removing nothing: how far each object moves.

    The independent check of a settled pile (run it with settings other than the ones that settled it):
    the same bodies and table as `settle_scene`, every body awake at the start.

    Returns
    -------
    ``{"displacement_m": (N,) float64, distance each mass centre moved, metres, in document order;
    "rotation_rad": (N,) float64; "left_table": (N,) bool, mass centre off the table square or below its top}``
    """
    physx = import_sapien().physx
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    half = scene.table_size_m / 2.0
    material = physx.PhysxMaterial(config.friction, config.friction, config.restitution)
    world = _physx_scene(scene.table_size_m, config, material)
    bodies = [_Body(world, obj, model, parts_of(model), material, config, inertia_of(model)) for obj, model in zip(scene.document.objects, scene.models)]
    for _ in range(max(1, math.ceil(duration_s / config.timestep_s - 1e-9))):
        world.step()
    ends = [b.T() for b in bodies]
    start = [b.start_T for b in bodies]
    return {
        "displacement_m": np.array([np.linalg.norm(b.centre_of_mass(e) - b.centre_of_mass(s)) for b, e, s in zip(bodies, ends, start)]),
        "rotation_rad": np.array([_angle(e, s) for e, s in zip(ends, start)]),
        "left_table": np.array([_off_table(b.centre_of_mass(e), half) for b, e in zip(bodies, ends)], dtype=bool),
    }
