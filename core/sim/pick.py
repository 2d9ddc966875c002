"""One pick in the simulation: plan, approach, grip, lift 10 cm, hold 1 s, and say what happened.

`PickSimulation` keeps a `SimWorld` (pile, table, arm) across attempts, so a clutter-removal round is a
sequence of `pick` calls on one world; `pick_once` is one attempt on a fresh world. An attempt:

1. plans the motions through the simulation's `ArmReach` (`biggrasp.sim.reach`: the arm's kinematics and the
   scene's collision model, `biggrasp.robots.motion.plan_approach`), the objects placed at their current poses,
   from the arm's joints now: an unreachable pose or a colliding approach ends the attempt before anything
   moves;
2. follows the move to the pre-grasp and the straight approach to the grip with the PD drives;
3. asks the executor to grip at the TCP pose actually reached, telling it the grasp's depth
   (`Executor.grip(world, pose, depth_m)`; the chameleon: its contact model on the scene re-built from the
   simulated poses, along the reached axis at the grasp's surface point, the TCP moved back by the gripping
   step; F_z as the attachment's force limit);
4. lifts by `lift_height_m` along world +z and holds `hold_s`, the executor watching for slip;
5. succeeds when the planned object is held, its mass centre risen by at least `lift_height_m` -
   `lift_tolerance_m`; the held object is then removed from the world, the arm set back to its home
   posture and the pile simulated until it is at rest again (the settle stage's rest test), for at most
   `settle_after_s`.

Every attempt ends in a `PickResult` whose ``reason`` is one of `REASONS`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.executor import Executor, Grasp, Grip
from biggrasp.objects.model import ObjectModel
from biggrasp.robots.iiwa14 import RobotPlacement, ToolConfig
from biggrasp.robots.kinematics import IKConfig
from biggrasp.robots.motion import COLLISION, UNREACHABLE, ApproachPlan, MotionConfig, MotionFailure, plan_lift
from biggrasp.scene.scene import Scene
from biggrasp.sim.executor import reached_pose
from biggrasp.sim.reach import ArmReach
from biggrasp.sim.world import SimConfig, SimWorld

SUCCESS = "success"
NO_SEAL = "no seal"
NO_GRIP = "no grip"
TOO_WEAK = "too weak"
DROPPED = "dropped during lift"
SLIPPED = "slipped"
WRONG_OBJECT = "wrong object lifted"
REASONS = (SUCCESS, UNREACHABLE, COLLISION, NO_SEAL, NO_GRIP, TOO_WEAK, DROPPED, SLIPPED, WRONG_OBJECT)


class PickConfig(Config):
    """Everything an attempt needs besides the scene, the grasp and the gripper."""

    tool: ToolConfig | None = Field(None, description="the gripper body on the flange; None: the executor's own (`Executor.tool`)")
    placement: RobotPlacement = Field(default_factory=RobotPlacement)
    ik: IKConfig = Field(default_factory=IKConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    sim: SimConfig = Field(default_factory=SimConfig)
    # Home: the TCP 0.40 m over the table, above its -x edge, tool pointing down.
    home_tcp_m: tuple[float, float, float] = Field((-0.15, 0.0, 0.40), description="TCP position of the home posture, world metres (tool pointing down)")
    hold_s: float = Field(1.0, ge=0.0, le=10.0, description="how long the lifted object must stay held, seconds")
    lift_tolerance_m: float = Field(0.02, ge=0.0, le=0.1, description="success needs the mass centre risen by at least lift_height_m minus this, metres")
    # 5 s: a can rolling to the table's edge after an attempt took about 3 s to leave it (a 2 s limit left it to roll
    # off under the next grasp); a pile at rest costs one rest window (docs/picking.md, "The pile comes to rest").
    settle_after_s: float = Field(5.0, ge=0.0, le=10.0, description="after an attempt the pile is simulated until it is at rest (`SimWorld.come_to_rest`), at most this long, seconds")
    collision_margin_m: float = Field(0.002, ge=0.0, le=0.05, description="planned motions keep this far from the scene, metres")
    # 0.2 s: an attempt of about 6 s gives about 30 samples, a 5 frames per second replay animation; sampling and
    # recording everything took 2.83 % of a 3-pile pick run (benchmarks/bench_replay.py; 3.35 % at 0.1 s).
    sample_s: float | None = Field(0.2, gt=0.0, le=10.0, description="the arm's links and the objects are sampled this often during an attempt, simulated seconds (None: no samples); for its record and replay")


@dataclass
class PickResult:
    """The outcome of one attempt.

    Attributes
    ----------
    success : the planned object lifted and held.
    reason : one of `REASONS` ("success" on success).
    detail : a sentence saying what happened.
    object_id : the planned object; removed_id: the object taken out of the pile (0: none).
    grip : the executor's `Grip` (None when the attempt ended before the grip).
    reached_tcp_T : (4, 4) world TCP pose at the grip (None before it).
    tcp_error_m : distance from the planned grip position to the reached one.
    max_tracking_error_rad : over all segments followed.
    lifted_m : how far the held object's mass centre rose.
    sim_time_s : simulated time of the attempt.
    fell_off : objects that left the table during the attempt (removed from the pile).
    timings : wall seconds by stage: ``planning`` (IK, collision checks), ``physics``, ``gripper``
        (the contact model at the reached pose).
    grasp : the grasp attempted.
    states : the arm and the pile at the end of each stage: dicts with ``stage``, ``time_s`` (simulated,
        from the attempt's start), ``q`` (7 joint angles, radians) and ``objects`` (id -> (4, 4) pose as
        nested lists, world frame).
    samples : the arm and the pile every `PickConfig.sample_s` of simulated time, at the attempt's start and
        at its end, as PhysX has them: dicts with ``time_s``, ``q`` (7,) float64 radians, ``link_names`` and
        ``links`` (L, 7) float64, ``object_ids`` and ``objects`` (N, 7) float64: world poses as ``x, y, z``
        (metres) and the quaternion ``qx, qy, qz, qw``. Empty when sampling is off.
    """

    success: bool
    reason: str
    detail: str
    object_id: int
    removed_id: int = 0
    grip: Grip | None = None
    reached_tcp_T: np.ndarray | None = None
    tcp_error_m: float = float("nan")
    max_tracking_error_rad: float = 0.0
    lifted_m: float = 0.0
    sim_time_s: float = 0.0
    fell_off: tuple[int, ...] = ()
    timings: dict = field(default_factory=dict)
    grasp: Grasp | None = None
    states: list = field(default_factory=list)
    samples: list = field(default_factory=list)

    def summary(self) -> dict:
        """JSON-ready summary."""
        return {
            "success": self.success,
            "reason": self.reason,
            "detail": self.detail,
            "object_id": self.object_id,
            "removed_id": self.removed_id,
            "force_limit_n": None if self.grip is None else self.grip.force_limit_n,
            "weight_n": None if self.grip is None else self.grip.weight_n,
            "tcp_error_m": self.tcp_error_m,
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "lifted_m": self.lifted_m,
            "sim_time_s": self.sim_time_s,
            "fell_off": list(self.fell_off),
            "timings": dict(self.timings),
            "grasp": None if self.grasp is None else self.grasp.summary(),
            "grip": None if self.grip is None else {"target": self.grip.target, "reason": self.grip.reason, "evaluation": _json_ready(self.grip.evaluation)},
            "reached_tcp_T": None if self.reached_tcp_T is None else np.asarray(self.reached_tcp_T).tolist(),
        }


class PickSimulation:
    """A pile and the arm in PhysX, picked from one attempt to the next.

    Parameters
    ----------
    scene : the (settled) pile.
    parts_of : model -> convex pieces, the same the settle stage used (`ScenePipeline.collision_parts`).
    executor : the gripper in the simulation (a plugin's `biggrasp.executor.Executor`).
    config : robot, motions and physics.

    Attributes
    ----------
    reach : the `ArmReach` every attempt is planned with (the arm's kinematics with the tool, the base
        transform, the home posture the arm returns to, the collision model of the pile and the table).
    world : the `SimWorld`.
    """

    def __init__(self, scene: Scene, parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]], executor: Executor, config: PickConfig | None = None) -> None:
        self.config = config or PickConfig()
        cfg = self.config
        self.executor = executor
        self.tool = cfg.tool if cfg.tool is not None else executor.tool
        self.reach = ArmReach(self.tool, cfg, scene, parts_of)
        self.world = SimWorld(scene, parts_of, self.tool, cfg.placement, self.reach.q_home, cfg.sim)
        executor.prepare(self.world)

    def scene(self) -> Scene:
        """The pile as it is now (simulated poses, picked objects gone)."""
        return self.world.scene()

    def remaining(self) -> list[int]:
        return sorted(self.world.bodies)

    def object_poses(self) -> dict[int, np.ndarray]:
        """Object id -> (4, 4) world pose of every object still in the pile."""
        return {int(oid): np.asarray(b.T(), dtype=np.float64) for oid, b in self.world.bodies.items()}

    def _state(self, stage: str, start_sim: float) -> dict:
        world = self.world
        return {"stage": stage, "time_s": world.time_s - start_sim, "q": [float(v) for v in world.q()],
                "objects": {int(oid): b.T().tolist() for oid, b in world.bodies.items()}}

    def _sample(self, time_s: float) -> dict:
        world = self.world
        links = world.robot.links
        if getattr(self, "_link_names", None) is None:
            self._link_names = tuple(link.name for link in links)
        bodies = list(world.bodies.items())
        poses = [link.entity_pose for link in links] + [b.entity.get_pose() for _, b in bodies]
        p = np.array([pose.p for pose in poses], dtype=np.float64).reshape(-1, 3)
        q = np.array([pose.q for pose in poses], dtype=np.float64).reshape(-1, 4)[:, [1, 2, 3, 0]]  # SAPIEN's w x y z -> x y z w
        xyzq = np.concatenate([p, q], axis=1)
        return {"time_s": time_s, "q": world.q(), "link_names": self._link_names, "links": xyzq[: len(links)],
                "object_ids": tuple(int(oid) for oid, _ in bodies), "objects": xyzq[len(links) :]}

    def plan(self, grasp: Grasp) -> ApproachPlan | MotionFailure:
        """The motions to `grasp` from the arm's configuration now, against the objects' poses now (IK and
        collision checks, as an attempt starts with them); nothing moves. A `MotionFailure` says why the arm
        cannot make the grasp (`UNREACHABLE`, `COLLISION`)."""
        world = self.world
        self.reach.place({oid: (b.model, b.T()) for oid, b in world.bodies.items()})
        return self.reach.check(grasp.point, grasp.approach, grasp.depth_m, grasp.object_id, grasp.closing_axis, q_start=world.q())

    def pick(self, grasp: Grasp, plan: ApproachPlan | MotionFailure | None = None) -> PickResult:
        """Attempt `grasp` on the pile as it is now; the world is left ready for the next attempt.

        `plan` is `plan(grasp)` made since the last attempt (so a caller that checked the motions first
        does not plan them twice); None plans them here.

        With `PickConfig.sample_s` set, the result's ``samples`` hold the arm and the pile at the start,
        before every physics step that falls on a multiple of ``sample_s`` and at the end (reading poses
        does not change the simulation).
        """
        if self.config.sample_s is None:
            return self._attempt(grasp, plan)
        world = self.world
        every = max(1, int(round(self.config.sample_s / world.timestep_s)))
        samples = [self._sample(0.0)]
        start_sim = world.time_s
        steps = [0]

        def sample() -> None:
            if steps[0] and steps[0] % every == 0:
                samples.append(self._sample(steps[0] * world.timestep_s))
            steps[0] += 1

        world.before_step.append(sample)
        try:
            result = self._attempt(grasp, plan)
        finally:
            world.before_step.remove(sample)
        samples.append(self._sample(world.time_s - start_sim))
        result.samples = samples
        return result

    def _attempt(self, grasp: Grasp, plan: ApproachPlan | MotionFailure | None) -> PickResult:
        cfg = self.config
        world = self.world
        executor = self.executor
        start_sim, start_physics = world.time_s, world.physics_s
        self._fell_off: list[int] = []
        states = [self._state("start", start_sim)]
        timings = {"planning": 0.0, "physics": 0.0, "gripper": 0.0}
        if plan is None:
            t0 = time.perf_counter()
            plan = self.plan(grasp)
            timings["planning"] += time.perf_counter() - t0

        def result(success: bool, reason: str, detail: str, **extra) -> PickResult:
            timings["physics"] = world.physics_s - start_physics
            states.append(self._state("end", start_sim))
            return PickResult(success, reason, detail, grasp.object_id, sim_time_s=world.time_s - start_sim, fell_off=tuple(self._fell_off), timings=timings,
                              grasp=grasp, states=states, **extra)

        if isinstance(plan, MotionFailure):
            return result(False, plan.reason, f"{plan.stage}: {plan.detail}")
        tracking = 0.0
        for stage, segment in (("pre-grasp", plan.to_pregrasp), ("approach", plan.approach)):
            done = world.follow(segment)
            tracking = max(tracking, done.max_tracking_error_rad)
            states.append(self._state(stage, start_sim))
        reached = world.tcp_T()
        planned_grip = self.reach.base_T @ plan.grip_T
        tcp_error = float(np.linalg.norm(reached[:3, 3] - planned_grip[:3, 3]))
        t1 = time.perf_counter()
        physics_before = world.physics_s
        grip = executor.grip(world, reached_pose(reached), grasp.depth_m)
        timings["gripper"] += time.perf_counter() - t1 - (world.physics_s - physics_before)  # a jaw's closing is physics
        states.append(self._state("grip", start_sim))
        common = {"grip": grip, "reached_tcp_T": reached, "tcp_error_m": tcp_error}
        if not grip.held:
            self._reset(grip)
            reason = grip.reason or NO_SEAL
            return result(False, reason, f"the gripper holds nothing at the reached pose ({reason}; model target {grip.evaluation.get('target', -1)}, "
                          f"force {grip.evaluation.get('force_n', 0.0):.2f} N)", max_tracking_error_rad=tracking, **common)
        held = grip.target
        start_com = world.centre_of_mass(held)
        t2 = time.perf_counter()
        lift = plan_lift(self.reach.kinematics, world.q(), cfg.motion, self.reach.base_T)
        timings["planning"] += time.perf_counter() - t2
        if isinstance(lift, MotionFailure):
            self._reset(grip)
            return result(False, lift.reason, f"{lift.stage}: {lift.detail}", max_tracking_error_rad=tracking, **common)

        def monitor() -> str:
            if executor.holding(world, grip):
                return ""
            executor.release(world, grip)
            return SLIPPED

        done = world.follow(lift, monitor)
        tracking = max(tracking, done.max_tracking_error_rad)
        states.append(self._state("lift", start_sim))
        weak = grip.force_limit_n < grip.weight_n
        if done.stopped:
            lifted = float(world.centre_of_mass(held)[2] - start_com[2]) if held in world.bodies else 0.0
            self._reset(grip)
            reason = TOO_WEAK if weak else DROPPED
            return result(False, reason, f"object {held} slipped out during the lift (holding {grip.force_limit_n:.2f} N, m g {grip.weight_n:.2f} N)", max_tracking_error_rad=tracking, lifted_m=lifted, **common)
        stopped = world.hold(cfg.hold_s, monitor)
        states.append(self._state("hold", start_sim))
        lifted = float(world.centre_of_mass(held)[2] - start_com[2]) if held in world.bodies else 0.0
        if stopped:
            self._reset(grip)
            reason = TOO_WEAK if weak else SLIPPED
            return result(False, reason, f"object {held} slipped out while held (holding {grip.force_limit_n:.2f} N, m g {grip.weight_n:.2f} N)", max_tracking_error_rad=tracking, lifted_m=lifted, **common)
        if lifted < cfg.motion.lift_height_m - cfg.lift_tolerance_m:
            self._reset(grip)
            return result(False, DROPPED, f"object {held} rose only {lifted * 1000:.0f} mm", max_tracking_error_rad=tracking, lifted_m=lifted, **common)
        executor.release(world, grip)
        world.remove(held)
        self._reset(grip)
        if held != grasp.object_id:
            return result(False, WRONG_OBJECT, f"object {held} was lifted instead of object {grasp.object_id}", removed_id=held, max_tracking_error_rad=tracking, lifted_m=lifted, **common)
        return result(True, SUCCESS, f"object {held} lifted {lifted * 1000:.0f} mm and held {cfg.hold_s:g} s", removed_id=held, max_tracking_error_rad=tracking, lifted_m=lifted, **common)

    def _reset(self, grip: Grip | None) -> None:
        """The arm back at home (set, not simulated: it has lifted clear or never left), the gripper let go and
        opened, the pile simulated until it is at rest, objects that fell off the table removed."""
        self.world.set_robot(self.reach.q_home)
        self.executor.release(self.world, grip)
        self.world.come_to_rest(self.config.settle_after_s)
        half = self.world.document.table_size_m / 2.0
        for oid in list(self.world.bodies):
            com = self.world.centre_of_mass(oid)
            if abs(com[0]) > half or abs(com[1]) > half or com[2] < 0.0:
                self.world.remove(oid)
                self._fell_off.append(oid)


def _json_ready(value):
    """Numbers, lists and dicts as JSON takes them (numpy scalars and arrays converted)."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def pick_once(scene: Scene, grasp: Grasp, executor: Executor, parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]], config: PickConfig | None = None) -> PickResult:
    """One attempt of `grasp` on a fresh simulation of `scene` (see `PickSimulation.pick`)."""
    return PickSimulation(scene, parts_of, executor, config).pick(grasp)
