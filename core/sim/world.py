"""The picking simulation's physics: the settled pile, the table and the arm in one PhysX CPU scene.

The pile is built exactly as the settle stage builds it (`biggrasp.scene.settle`: the same bodies, the
same convex pieces, masses, inertias, materials and solver settings, the same static table), so a
settled pile stands here as it stood there. The arm is the URDF of `biggrasp.robots.iiwa14` with its
tool, loaded as a fixed-base articulation: gravity is off on its links (standing in for the robot
controller's gravity compensation), and each joint has a PD drive (force-limited by the datasheet's
joint torques) that follows a `Trajectory` with position and velocity targets. The robot's shapes do
not collide with each other; they collide with the objects and the table.

No renderer: SAPIEN 3 on the CPU, headless (`sapien.Scene([PhysxCpuSystem()])`).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.objects.collision import import_sapien
from biggrasp.objects.model import ObjectModel
from biggrasp.robots.iiwa14 import JOINT_NAMES, TCP_LINK, RobotPlacement, ToolConfig, joint_limits, robot_urdf
from biggrasp.robots.motion import Trajectory
from biggrasp.scene.scene import Scene

# The settle stage's own construction of the pile's bodies and of the scene with its table, reused so
# that both simulations are the same physics (no copy to drift apart).
from biggrasp.scene.settle import SettleConfig, _Body, _matrix, _PileState, _physx_scene, _sapien_pose

ROBOT_COLLISION_GROUPS = [1, 1, 1 << 30, 0]  # shapes sharing a bit of the third group never collide: no robot self-collision


class SimConfig(Config):
    """Physics of the picking simulation."""

    physics: SettleConfig = Field(default_factory=SettleConfig, description="materials, solver and step of the pile: the settle stage's")
    # Stiff enough that the arm tracks its trajectories to well under a milliradian (tests/test_sim_world.py);
    # the damping is about critical for the heaviest links' inertia (~3 kg m^2 about the shoulder).
    drive_stiffness_nm_rad: float = Field(1.0e4, gt=0.0, le=1e8, description="PD drive stiffness of every joint, N m / rad")
    drive_damping_nms_rad: float = Field(500.0, ge=0.0, le=1e7, description="PD drive damping of every joint, N m s / rad")
    settle_steps: int = Field(25, ge=0, le=10000, description="steps the arm is given after a segment's last target before its pose is read")
    tracking_limit_rad: float = Field(0.02, gt=0.0, le=1.0, description="a segment whose tracking error exceeds this (any joint) is reported as not tracked")


@dataclass(frozen=True)
class SegmentResult:
    """What the arm did on one trajectory segment.

    Attributes
    ----------
    q : (7,) joint angles reached at the end, radians.
    tcp_T : (4, 4) TCP pose reached, world frame (the pose the gripper is evaluated at).
    max_tracking_error_rad : largest |q - q_desired| of any joint at any step.
    tracked : max_tracking_error_rad within the config's limit.
    steps : physics steps taken.
    stopped : the monitor's reason when it stopped the segment early, else "".
    """

    q: np.ndarray
    tcp_T: np.ndarray
    max_tracking_error_rad: float
    tracked: bool
    steps: int
    stopped: str = ""


class SimWorld:
    """A pile (as a `Scene`), the table and the arm in one PhysX scene.

    Parameters
    ----------
    scene : the pile; every object becomes a dynamic body at its document pose.
    parts_of : model -> its convex pieces (`objects.collision.collision_parts`, e.g.
        `ScenePipeline.collision_parts`), the same the settle stage used.
    tool, placement : the gripper body on the flange and where the base stands.
    q_home : (7,) radians the arm starts at.
    config : physics settings.

    ``physics_s`` adds up the wall time spent stepping PhysX.
    """

    def __init__(self, scene: Scene, parts_of: Callable[[ObjectModel], tuple[np.ndarray, ...]], tool: ToolConfig, placement: RobotPlacement, q_home: np.ndarray, config: SimConfig | None = None) -> None:
        sapien = import_sapien()
        physx = sapien.physx
        self.config = config or SimConfig()
        physics = self.config.physics
        self.document = scene.document
        self.material = physx.PhysxMaterial(physics.friction, physics.friction, physics.restitution)
        self.world = _physx_scene(scene.table_size_m, physics, self.material)
        self.bodies: dict[int, _Body] = {}
        for obj, model in zip(scene.document.objects, scene.models):
            self.bodies[obj.id] = _Body(self.world, obj, model, parts_of(model), self.material, physics)
        self.timestep_s = physics.timestep_s
        self.time_s = 0.0
        self.physics_s = 0.0
        self.before_step: list[Callable[[], None]] = []  # called before every PhysX step (a gripper's bodies following the TCP)
        self.base_T = placement.base_T()
        self.robot = self._load_robot(tool, placement)
        self.joints = list(self.robot.active_joints)
        self.tcp_link = next(link for link in self.robot.links if link.name == TCP_LINK)
        self.tool_link = next(link for link in self.robot.links if link.name == "tool_body")
        self.set_robot(q_home)

    def _load_robot(self, tool: ToolConfig, placement: RobotPlacement):
        sapien = import_sapien()
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "iiwa14_tool.urdf")
            with open(path, "w") as f:
                f.write(robot_urdf(tool))
            loader = self.world.create_urdf_loader()
            loader.fix_root_link = True
            loader.set_material(self.material.static_friction, self.material.dynamic_friction, self.material.restitution)
            robot = loader.load(path)
        names = tuple(j.name for j in robot.active_joints)
        if names != JOINT_NAMES:
            raise ValueError(f"unexpected joints in the robot: {names}")
        robot.set_root_pose(_sapien_pose(placement.base_T()))
        cfg = self.config
        efforts = joint_limits(robot_urdf(tool)).effort  # the datasheet's joint torques, N m
        for joint, effort in zip(robot.active_joints, efforts):
            joint.set_drive_properties(cfg.drive_stiffness_nm_rad, cfg.drive_damping_nms_rad, float(effort), "force")
        for link in robot.links:
            link.disable_gravity = True
            for shape in link.collision_shapes:
                shape.set_collision_groups(ROBOT_COLLISION_GROUPS)
                shape.contact_offset = cfg.physics.contact_offset_m
                shape.rest_offset = 0.0
        return robot

    # -- the arm ---------------------------------------------------------------------------------

    def set_robot(self, q: np.ndarray) -> None:
        """Put the arm at q (7,) radians at rest, drives holding it there (a teleport, not a motion)."""
        q = np.asarray(q, dtype=np.float64).reshape(7)
        self.robot.set_qpos(q.astype(np.float32))
        self.robot.set_qvel(np.zeros(7, dtype=np.float32))
        self._drive(q, np.zeros(7))

    def _drive(self, q: np.ndarray, qd: np.ndarray) -> None:
        for joint, target, speed in zip(self.joints, q, qd):
            joint.set_drive_target(float(target))
            joint.set_drive_velocity_target(float(speed))

    def q(self) -> np.ndarray:
        return np.asarray(self.robot.get_qpos(), dtype=np.float64)

    def tcp_T(self) -> np.ndarray:
        """(4, 4) world pose of the TCP."""
        return _matrix(self.tcp_link.entity_pose)

    def follow(self, trajectory: Trajectory, monitor: Callable[[], str] | None = None) -> SegmentResult:
        """Drive the arm along `trajectory`, then let it settle `settle_steps` steps on the last target.

        `monitor` is called after every step; a non-empty string it returns stops the segment there
        (e.g. an attachment that slipped) and is reported as ``stopped``.
        """
        steps = int(np.ceil(trajectory.duration_s / self.timestep_s - 1e-9))
        worst = 0.0
        stopped = ""
        for k in range(1, steps + self.config.settle_steps + 1):
            q_des, qd_des = trajectory.at(k * self.timestep_s)
            self._drive(q_des, qd_des if k <= steps else np.zeros(7))
            self.step()
            worst = max(worst, float(np.max(np.abs(self.q() - q_des))))
            if monitor is not None:
                stopped = monitor()
                if stopped:
                    break
        return SegmentResult(self.q(), self.tcp_T(), worst, worst <= self.config.tracking_limit_rad, k, stopped)

    def hold(self, duration_s: float, monitor: Callable[[], str] | None = None) -> str:
        """Keep the arm on its current targets for `duration_s`; the monitor's stop reason, or ""."""
        for _ in range(int(np.ceil(duration_s / self.timestep_s - 1e-9))):
            self.step()
            if monitor is not None:
                stopped = monitor()
                if stopped:
                    return stopped
        return ""

    def come_to_rest(self, limit_s: float) -> bool:
        """Keep the arm on its targets until every object on the table is at rest, for at most `limit_s`
        simulated seconds; whether the pile came to rest.

        At rest is the settle stage's test (`SettleConfig`): over a window of `rest_duration_s`, every mass
        centre moved less than `rest_linear_speed_m_s` times the window and turned less than
        `rest_angular_speed_rad_s` times it. Windows follow each other from now on, so a pile already at
        rest costs one window (the last one shorter where `limit_s` ends it); an object whose mass centre is
        off the table square or below its top is not waited for (the caller removes it).
        """
        physics = self.config.physics
        window = max(1, int(np.ceil(physics.rest_duration_s / self.timestep_s - 1e-9)))
        left = int(np.ceil(limit_s / self.timestep_s - 1e-9))
        bodies = list(self.bodies.values())
        half = self.document.table_size_m / 2.0
        while bodies and left > 0:
            mark = _PileState(bodies)
            steps = min(window, left)
            self.step(steps)
            left -= steps
            state = _PileState(bodies)
            if (state.rested(mark, physics, steps * self.timestep_s) | state.off_table(half)).all():
                return True
        return not bodies

    # -- physics and the pile ---------------------------------------------------------------------

    def step(self, count: int = 1) -> None:
        t0 = time.perf_counter()
        for _ in range(count):
            for hook in self.before_step:
                hook()
            self.world.step()
        self.physics_s += time.perf_counter() - t0
        self.time_s += count * self.timestep_s

    def object_T(self, object_id: int) -> np.ndarray:
        """(4, 4) world pose of an object still in the world."""
        return self.bodies[object_id].T()

    def centre_of_mass(self, object_id: int) -> np.ndarray:
        return self.bodies[object_id].centre_of_mass()

    def remove(self, object_id: int) -> None:
        """Take an object out of the world (picked, or fallen off the table)."""
        body = self.bodies.pop(object_id)
        self.world.remove_entity(body.entity)

    def scene(self) -> Scene:
        """The pile as it is now: the objects still in the world at their simulated poses (ids kept)."""
        placed, models = [], []
        for obj in self.document.objects:
            body = self.bodies.get(obj.id)
            if body is None:
                continue
            T = body.T()
            placed.append(obj.model_copy(update={"pose": T.tolist(), "centre_of_mass_m": body.centre_of_mass(T).tolist()}))
            models.append(body.model)
        return Scene(document=self.document.model_copy(update={"objects": placed}), models=tuple(models))
