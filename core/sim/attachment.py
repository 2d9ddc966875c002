"""A force-limited attachment between the TCP and an object: how a soft pad or a suction cup holds in PhysX.

`ForceLimitedAttachment` is a PhysX D6 drive between the TCP link and the object, stiff and damped, whose
force limit on each linear axis is a holding force F (and whose torque limit is F times a lever). A grip
weaker than what lifting, accelerating, collisions and neighbours demand lets the object lag; once it lags
more than `AttachmentConfig.slip_tolerance_m` (or turns more than `slip_tolerance_rad`) out of its
gripped pose, it has slipped.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.objects.collision import import_sapien
from biggrasp.scene.settle import _sapien_pose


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


def pose_lag(expected_T: np.ndarray, actual_T: np.ndarray, point: np.ndarray | None = None) -> tuple[float, float]:
    """(metres, radians) how far a body at (4, 4) `actual_T` lags behind where it should be, `expected_T`: the
    distance its frame's `point` (3,) (None: its origin) moved, and the angle it turned."""
    turn = expected_T[:3, :3].T @ actual_T[:3, :3]
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(turn)) - 1.0) / 2.0)))
    if point is None:
        return float(np.linalg.norm(actual_T[:3, 3] - expected_T[:3, 3])), angle
    return float(np.linalg.norm((actual_T[:3, :3] - expected_T[:3, :3]) @ point + actual_T[:3, 3] - expected_T[:3, 3])), angle


class ForceLimitedAttachment:
    """A D6 drive between the TCP link and an object body, at the TCP, its pull capped at `force_limit_n`
    per axis and its torque at `torque_limit_nm`."""

    def __init__(self, world, object_id: int, force_limit_n: float, torque_limit_nm: float, config: AttachmentConfig) -> None:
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
        return pose_lag(self.world.tcp_T() @ self.relative, self.world.object_T(self.object_id))

    def remove(self) -> None:
        body = self.world.bodies.get(self.object_id)
        if body is not None:
            body.entity.remove_component(self.drive)
        self.drive = None

    def slipped(self) -> bool:
        """Whether the object lags or turns beyond the slip tolerances."""
        distance, angle = self.offset()
        return distance > self.config.slip_tolerance_m or angle > self.config.slip_tolerance_rad
