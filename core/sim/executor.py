"""How a gripper holds an object in the simulation: the `Executor` shape and the chameleon's executor.

An executor is asked to grip once the arm has reached the grip pose: it evaluates its gripper at the
pose actually reached on the scene as it is then, and holds (or not) the object its contact model says
the gripper rests on. While the arm moves it is asked, every physics step, whether it still holds
(`monitor`); it lets go when the object has slipped out of the grip.

`ChameleonExecutor` holds through a force-limited attachment: a PhysX D6 drive between the TCP and the
object, stiff and damped, whose force limit on each linear axis is the holding force F_z the chameleon
contact model computes at the reached pose (and whose torque limit is F_z x the pad's rim radius). A
grip weaker than what lifting, accelerating, collisions and neighbours demand lets the object lag;
once it lags more than `slip_tolerance_m` (or turns more than `slip_tolerance_rad`) out of its gripped
pose, it has slipped and is released.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.objects.collision import import_sapien
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.scene.settle import _sapien_pose
from biggrasp.sim.world import SimWorld


@dataclass(frozen=True)
class Grip:
    """The outcome of gripping at the reached pose.

    Attributes
    ----------
    held_id : the object now held (>= 1), or 0 when nothing is held.
    target_id : the object the gripper's contact model says it rests on (0 the table, -1 nothing).
    force_limit_n : the attachment's force limit, newtons (0 when nothing is held).
    weight_n : m g of the held object, newtons (0 when nothing is held).
    reason : "" when an object is held, else why not (e.g. "no seal").
    evaluation : the contact model's JSON-ready numbers at the reached pose.
    """

    held_id: int
    target_id: int
    force_limit_n: float
    weight_n: float
    reason: str = ""
    evaluation: dict = field(default_factory=dict)


class Executor(Protocol):
    """What the picking loop asks of a gripper in the simulation."""

    def grip(self, world: SimWorld) -> Grip:
        """Evaluate the gripper at the TCP pose the arm has reached and hold what it holds."""
        ...

    def monitor(self) -> str:
        """Called after every physics step while holding: "" while the object is held, else "slipped"
        (the executor has then released it)."""
        ...

    def release(self) -> None:
        """Let go of whatever is held (no effect when nothing is)."""
        ...


class AttachmentConfig(Config):
    """The force-limited attachment that stands in for a soft gripper's hold.

    The drive acts at the TCP (the pad's centre). Its linear spring reaches the force limit F at
    `yield_m` (stiffness F / yield_m), so whatever the object's mass, any load below F moves it less than
    that, and a larger one pulls it out of the grip; the angular spring likewise reaches the torque limit
    at `yield_rad`. Damping is `damping_ratio` of critical for the object's mass (its moment of inertia
    about the TCP for the angular drive). A stiffness scaled by the object's mass instead let light
    objects be pulled out of the grip by far less than F.
    """

    yield_m: float = Field(0.002, gt=0.0, le=0.05, description="the linear spring reaches the force limit at this stretch, metres")
    yield_rad: float = Field(0.05, gt=0.0, le=1.0, description="the angular spring reaches the torque limit at this turn, radians")
    damping_ratio: float = Field(1.0, ge=0.0, le=10.0, description="1: critically damped")
    slip_tolerance_m: float = Field(0.01, gt=0.0, le=0.2, description="the object has slipped once it lags this far from its gripped pose, metres")
    slip_tolerance_rad: float = Field(0.35, gt=0.0, le=math.pi, description="... or has turned this far, radians")


class ForceLimitedAttachment:
    """A D6 drive between the TCP link and an object body, at the TCP, its pull capped at `force_limit_n`
    per axis and its torque at `torque_limit_nm`."""

    def __init__(self, world: SimWorld, object_id: int, force_limit_n: float, torque_limit_nm: float, config: AttachmentConfig) -> None:
        physx = import_sapien().physx
        self.world, self.object_id, self.config = world, object_id, config
        body = world.bodies[object_id]
        tcp_T = world.tcp_T()
        object_T = body.T()
        self.relative = np.linalg.inv(tcp_T) @ object_T  # object pose in the TCP frame when gripped
        drive = physx.PhysxDriveComponent(body.body)
        drive.parent = world.tcp_link
        drive.pose_in_parent = _sapien_pose(np.eye(4))
        drive.pose_in_child = _sapien_pose(np.linalg.inv(self.relative))  # the TCP in the object's frame
        # PhysX caps a D6 drive by an impulse per step (SAPIEN leaves PxConstraintFlag::eDRIVE_LIMITS_ARE_FORCES
        # unset), so a force limit F is given as F dt (tests/test_sim_attachment.py holds 1 kg by 10.5 N, not by 9 N).
        dt = world.timestep_s
        mass = float(body.body.mass)
        lever = float(np.linalg.norm(body.centre_of_mass(object_T) - tcp_T[:3, 3]))
        moment = float(np.max(body.body.inertia)) + mass * lever**2
        k = float(force_limit_n) / config.yield_m
        k_turn = float(torque_limit_nm) / config.yield_rad
        for axis in ("x", "y", "z"):
            getattr(drive, f"set_limit_{axis}")(-math.inf, math.inf)
            getattr(drive, f"set_drive_property_{axis}")(k, 2.0 * config.damping_ratio * math.sqrt(k * mass), float(force_limit_n) * dt, "force")
        drive.set_limit_cone(math.pi, math.pi)
        drive.set_limit_twist(-math.pi, math.pi)
        drive.set_drive_property_slerp(k_turn, 2.0 * config.damping_ratio * math.sqrt(k_turn * moment), float(torque_limit_nm) * dt, "force")
        drive.set_drive_target(_sapien_pose(np.eye(4)))
        body.entity.add_component(drive)
        # A body resting in the pile is usually asleep, and PhysX does not wake it for a joint whose other
        # end is an articulation link: it would stay on the table while the gripper rises.
        body.body.wake_up()
        self.drive = drive

    def offset(self) -> tuple[float, float]:
        """(metres, radians) the object lags behind its gripped pose (its frame's origin, its rotation)."""
        expected = self.world.tcp_T() @ self.relative
        actual = self.world.object_T(self.object_id)
        turn = expected[:3, :3].T @ actual[:3, :3]
        angle = math.acos(max(-1.0, min(1.0, (float(np.trace(turn)) - 1.0) / 2.0)))
        return float(np.linalg.norm(actual[:3, 3] - expected[:3, 3])), angle

    def remove(self) -> None:
        body = self.world.bodies.get(self.object_id)
        if body is not None:
            body.entity.remove_component(self.drive)
        self.drive = None


class ChameleonExecutor:
    """The chameleon DHEF pad in the simulation: F_z of `ChameleonContactModel.evaluate` at the reached
    pose, on the scene re-built from the simulated object poses, as the force limit of the attachment.

    Parameters
    ----------
    spec : the pad's parameters (`biggrasp.plugins.chameleon_dhef.spec.ChameleonSpec`).
    config : the attachment.
    device : Warp device of the contact model.
    contact_tolerance_m : the pad's face must be within this of the surface along the axis (the TCP at
        most this far short of the surface the model finds below it), metres.
    """

    def __init__(self, spec, config: AttachmentConfig | None = None, device: str = "cpu", contact_tolerance_m: float = 0.003) -> None:
        from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel

        self.spec = spec
        self.contact_tolerance_m = contact_tolerance_m
        self.config = config or AttachmentConfig()
        self.model = ChameleonContactModel(spec, device)
        self.attachment: ForceLimitedAttachment | None = None

    def grip(self, world: SimWorld) -> Grip:
        tcp = world.tcp_T()
        approach = -tcp[:3, 2]  # the pad moves along the TCP's z, i.e. along -a
        if approach[2] <= 0.0:
            return Grip(0, -1, 0.0, 0.0, "no seal", {"note": "the tool points upwards"})
        scene = world.scene()
        forces = self.model.forces(scene, tcp[:3, 3][None].astype(np.float32), approach[None].astype(np.float32))
        row = forces.row(0)
        target = int(forces.target[0])
        force = float(forces.force_z_n[0])
        # The model finds the surface along the axis through the TCP, wherever the TCP is: a pad that
        # stopped short of it (by more than the tolerance) touches nothing.
        gap = float(np.dot(tcp[:3, 3] - forces.grasp_point[0], approach)) - float(forces.lift_m[0])
        row["gap_m"] = gap
        if gap > self.contact_tolerance_m:
            return Grip(0, target, 0.0, 0.0, "no seal", row)
        if target < 1 or target not in world.bodies or force <= 0.0:
            return Grip(0, target, 0.0, 0.0, "no seal", row)
        weight = float(world.bodies[target].model.mass_kg) * STANDARD_GRAVITY_M_S2
        self.attachment = ForceLimitedAttachment(world, target, force, force * self.spec.bottom_radius_m, self.config)
        return Grip(target, target, force, weight, "", row)

    def monitor(self) -> str:
        if self.attachment is None:
            return ""
        distance, angle = self.attachment.offset()
        if distance > self.config.slip_tolerance_m or angle > self.config.slip_tolerance_rad:
            self.release()
            return "slipped"
        return ""

    def release(self) -> None:
        if self.attachment is not None:
            self.attachment.remove()
            self.attachment = None
