"""The parallel jaw in the picking simulation: two fingers that close with a force limit, held by friction alone.

Nothing of the jaw's contact model decides the outcome here: the fingers are PhysX bodies, and whatever
they hold, they hold through their contacts' friction. That makes the simulation an independent check of
the model (`JawContactModel`, whose holding force along the approach is 2 μ F): the model is evaluated at
the reached pose only for the record.

Each finger is a box (thickness T along the closing axis, width b, length D below the palm) on a PhysX D6
joint to the TCP link: locked on every axis but the closing axis (the TCP's x), along which it slides
between fully open (its inner face at W / 2 from the centre) and the centre, driven towards the centre at
the closing speed with a small force (``FingerConfig.closing_force_n``; PhysX caps drives by an impulse per
step, so the cap is that force times dt). Once both fingers have stopped on one object each becomes a spring
reaching F (the spec's ``grip_force_n``) where it rests: each presses the object with F, so the fingers hold
at most 2 μ F along the approach. The springs' targets then follow the opening (``squeeze_follows``), so the
force stays F as the object settles or narrows between the fingers, as a force-controlled jaw's does.
Whether the object has slipped is measured at its mass centre.
The fingers have gravity off (the gripper's own drive carries them), do not collide with the robot or each
other, and touch the objects with the spec's friction μ: PhysX averages the two materials' coefficients, so
the finger material's is 2 μ - μ_object.

Objects lighter than ``FingerConfig.scale_below_kg`` are gripped by fingers scaled down with them: the
fingers' mass, inertia and turning spring and their closing and squeezing forces times m / scale_below_kg
(the lightest object in their path while closing, the object both rest on for the squeeze). Every
acceleration stays as it was, so PhysX integrates what it resolves for an object of that mass; such an object
is held by at most 2 μ F m / scale_below_kg. While squeezed it is given the angular damping
``FingerConfig.held_angular_damping_per_s``: the rolling resistance of real pads, which PhysX's point contacts
lack (without it a sub-gram ball rolled out of the fingers at some yaws, and which ones changed with a 1e-11 m
shift of its start).

The TCP is the fingertips' centre: the palm is D above it. A grasp of the labels puts the fingertips the
label's ``depth_m`` below its grasp point with the TCP's x along the label's closing axis.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.executor import Grasp, Grip
from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.objects.collision import import_sapien
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.sim.attachment import pose_lag

NO_GRIP = "no grip"


class FingerConfig(Config):
    """How the simulated fingers move (ours: quick enough to close within the grip time, light and stiff)."""

    close_s: float = Field(0.5, gt=0.0, le=5.0, description="simulated time the fingers are given to close at the grip, seconds")
    closing_speed_m_s: float = Field(0.1, gt=0.0, le=5.0, description="speed the fingers close at, m/s (0.1 m/s: 0.43 s for the full stroke; a 2F-85 closes at 0.02-0.15 m/s)")
    saturation_m_s: float = Field(0.01, gt=0.0, le=1.0, description="the velocity drive reaches the force limit F when the finger lags the closing speed by this, m/s")
    # With the pile's 8 TGS position iterations, 40 N fingers closed straight through 10 g YCB shells (4 attempts of
    # 2 household piles); 32 held them (2 lifted). PhysX solves an island with the most iterations of its bodies.
    solver_position_iterations: int = Field(32, ge=1, le=255, description="TGS position iterations of the fingers (and of the island they touch)")
    # Near the edge of its cone friction needed more: a 42 g pyramid squeezed on faces 23.2 degrees from the closing axis
    # (inside mu = 0.5's 26.6: Coulomb holds it with 4.7 N to spare against 0.41 N) slid out with 32 position iterations
    # and was lifted with 64, 96, 128 or 255; in clutter 128 held 22 of 34 household and 28 of 43 adversarial grasps
    # where 32 held 17 and 22. But a 0.37 kg cube squeezed by 2 x 5 N on vertical faces (72 % of 2 mu F) crept down the
    # fingers by 9 mm over the lift with 32 and by 10-12 mm, past the slip tolerance, with 48 to 255 (docs/picking.md):
    # neither count lands on the closed form everywhere, so the default keeps the closing's.
    held_position_iterations: int | None = Field(None, ge=1, le=255, description="TGS position iterations of the fingers (and of their island) from the squeeze until they let go (None: solver_position_iterations)")
    turn_stiffness_nm_rad: float = Field(1.0e4, gt=0.0, le=1e8, description="angular spring that keeps each finger square to the hand, N m / rad")
    # Closing through light objects (1.7-5 g YCB markers, screwdrivers, scissors at scale 0.5): the closing velocity
    # drive pushed each finger with up to F (40 N) however far it had sunk in, and against a few grams between two
    # 48 g fingers the impulse F dt the solver leaves unresolved carried a finger through the object within a few
    # steps of the second contact (10 of 40 such grasps; switching to the spring once the fingers had stalled did
    # not change it: they went through before stalling). 64 / 128 position iterations: 8 / 1 of 40 (at 2-4 times
    # the cost); closing at 0.05 m/s: 18 of 40; a depenetration speed limit of 0.5 m/s: 15 of 40. What ends it:
    # the fingers close under a small force (closing_force_n, enough to push a light object, not to drive a finger
    # through one) and squeeze with F only through the spring, whose force falls to 0 once the finger is
    # squeeze_m past where it stopped: 0 of 40, and 22 of the 40 held instead of 7 (docs/picking.md).
    squeeze_on_contact: bool = Field(True, description="turn the fingers into springs (squeeze) once both touch one object and have stopped, instead of after close_s")
    stalled_m_s: float = Field(0.005, gt=0.0, le=1.0, description="the fingers have stopped closing when their opening shrinks slower than this, m/s ...")
    stalled_steps: int = Field(3, ge=1, le=1000, description="... over this many steps in a row")
    closing_force_n: float | None = Field(5.0, gt=0.0, le=1.0e4, description="force cap of the closing drive before the squeeze, newtons (None: the squeeze F)")
    squeeze_settle_s: float = Field(0.1, ge=0.0, le=2.0, description="simulated time the springs are given to settle after that, seconds")
    squeeze_m: float = Field(0.002, gt=0.0, le=0.05, description="once closed, each finger's spring aims this far past where it rests, reaching F there, metres")
    # Of 69 drops of 147 centroid-planner grasps in household and adversarial clutter (10 isolated and 10 stacked piles
    # each, benchmarks/jaw_clutter_drops.py), 13 held by Coulomb's closed form at the grip and lost the squeeze before
    # they slipped: a tuna can's fingertip edges slid up its rounded side, each finger followed it inward and the
    # spring, anchored where the finger first rested, ran out of travel (37 N to 0 within 7 mm of lift). A real jaw's
    # motor keeps its set force as the fingers close further on a yielding or narrowing object (a 2F-85 keeps closing
    # towards its target when the object slips), so the springs' targets follow the opening (docs/picking.md).
    squeeze_follows: bool = Field(True, description="while squeezing an object of at least scale_below_kg, the springs' targets follow the fingers' opening (squeeze_m inside it, about where they first rested), so each finger keeps pressing with F however far it closes; False: anchored where they first rested")
    finger_density_kg_m3: float = Field(10000.0, gt=0.0, le=20000.0, description="density of the finger boxes (48 g each at the defaults; lighter fingers tunnel through thin walls)")
    # Under a few grams the fingers still ended inside the object (61 of 65 label grasps of 0.2-2 g built-ins,
    # benchmarks/jaw_light_objects.py): the solver cannot balance two 5-40 N pushes on a body that light (F dt^2 / m
    # is metres), and 48 g fingers meeting it at the closing speed sank in and were thrown back out. More position
    # iterations (128 / 255: 15 / 8 of 31), heavier or lighter fingers alone (20000 / 1000 / 100 kg/m^3: 31 of 31),
    # a 0.5 / 0.05 N closing force (22 / 16 of 31), a 0.2 mm squeeze spring (22 of 31; with 0.05 N closing 0 of 31,
    # but 21 of those 31 grasps then dropped the object: the squeeze never reached the object) did not end it.
    # What does: below this mass the fingers' mass, inertia and turning spring and their closing and squeezing
    # forces are scaled by m / scale_below_kg, so PhysX integrates the same accelerations as for an object of
    # this mass, which it resolves (0.1-0.45 mm deep at 8-92 g). Scaled from 10 g: 1 of 65 (a 0.74 g cube 1.8 mm
    # deep during the lift); from 20 g: 0 of 65 (docs/picking.md).
    scale_below_kg: float | None = Field(0.020, gt=0.0, le=10.0, description="objects lighter than this are gripped by fingers scaled down with them (masses and forces by m / this), kilograms (None: never)")
    # A sub-gram ball (13.2 mm across, 0.6 g) squeezed at two vertices of its convex hull that lie at different heights
    # (1.2 mm above and below its centre: a couple of F times 2.5 mm) rolled between the fingers as soon as the table no
    # longer held it, turning past slip_tolerance_rad during the lift (47 of 180 picks: 18 yaws, 10 start offsets of
    # 0-1 um), although holding that couple needs about 0.2 N of the 0.55 N of friction mu F allows. Which picks rolled
    # changed with a 1e-11 m offset of the start. Neither more solver iterations, a torsional patch radius, smaller contact or rest
    # offsets, a slower depenetration, a shorter step nor weaker forces ended it; angular damping of the held object,
    # the rolling resistance real finger pads give and PhysX lacks, does (docs/picking.md).
    held_angular_damping_per_s: float | None = Field(20.0, ge=0.0, le=1000.0, description="angular damping of an object lighter than scale_below_kg while the fingers squeeze it, 1/s (None: the pile's own)")
    # The meshes' own origins lie 30-114 mm from their mass centres for 23 of the 38 household and adversarial objects of
    # these piles (a baseball's 30 mm from the centre of a 37 mm ball): measured there, a 6.4 degree turn of a sugar box
    # settling flat against the fingers moved its origin 10.5 mm and was called a drop, though with the tolerance
    # raised it was lifted and held (docs/picking.md). The mass centre is where the object is, whatever its mesh's frame.
    slip_at_mass_centre: bool = Field(True, description="measure the slip (slip_tolerance_m) at the object's mass centre; False: at its mesh's origin")
    slip_tolerance_m: float = Field(0.01, gt=0.0, le=0.2, description="the object has slipped once it lags this far from its gripped pose, metres")
    slip_tolerance_rad: float = Field(0.35, gt=0.0, le=math.pi, description="... or has turned this far, radians")


def jaw_tool(spec: JawSpec) -> ToolConfig:
    """The gripper's body on the flange: a cylinder about as wide as the open jaw's base (a Robotiq 2F-85 is
    about 75 mm across, 130 mm long with its fingers), and the fingers' length D beyond it to the TCP. The
    fingers are not the tool's collision shape: they are simulated bodies of their own."""
    return ToolConfig(body_radius_m=0.0375, body_length_m=0.100, pad_length_m=spec.finger_depth_m, body_mass_kg=0.9)


class JawFingers:
    """The two finger bodies and their joints in one world."""

    def __init__(self, world, spec: JawSpec, config: FingerConfig) -> None:
        from biggrasp.scene.settle import _sapien_pose
        from biggrasp.sim.world import ROBOT_COLLISION_GROUPS

        sapien = import_sapien()
        physx = sapien.physx
        self.world, self.spec, self.config = world, spec, config
        object_friction = float(world.material.static_friction)
        finger_friction = 2.0 * spec.friction - object_friction
        if finger_friction < 0.0:
            raise ValueError(f"a jaw friction of {spec.friction} is below half the objects' {object_friction}: PhysX averages the two")
        material = physx.PhysxMaterial(finger_friction, finger_friction, 0.0)
        half = np.array([spec.finger_thickness_m / 2.0, spec.finger_width_m / 2.0, spec.finger_depth_m / 2.0], dtype=np.float32)
        physics = world.config.physics
        force = spec.grip_force_n
        # A velocity drive: force c (v_target - v), capped at F, so a free finger closes at the closing speed and
        # one resting on the object presses it with F.
        c = force / config.saturation_m_s
        # The fingers' joints hang on a kinematic "hand" that follows the TCP step by step: with the TCP link of
        # the articulation as their parent, PhysX gave the fingers' contacts no friction at all (a 0.18 kg cube
        # stayed on the table under a 2 x 5 N squeeze), while on a kinematic body they lift it as 2 mu F allows.
        hand = physx.PhysxRigidDynamicComponent()
        hand.kinematic = True
        hand_entity = sapien.Entity()
        hand_entity.name = "jaw hand"
        hand_entity.add_component(hand)
        hand_entity.set_pose(_sapien_pose(world.tcp_T()))
        world.world.add_entity(hand_entity)
        self.hand, self.hand_entity = hand, hand_entity
        world.before_step.append(self.follow)
        self.bodies, self.drives, self.entities, self.signs = [], [], [], (1.0, -1.0)
        for sign in self.signs:
            shape = physx.PhysxCollisionShapeBox(half, material)
            shape.set_collision_groups(ROBOT_COLLISION_GROUPS)
            shape.contact_offset = physics.contact_offset_m
            shape.rest_offset = 0.0
            shape.density = config.finger_density_kg_m3
            body = physx.PhysxRigidDynamicComponent()
            body.attach(shape)
            body.disable_gravity = True
            body.solver_position_iterations = config.solver_position_iterations
            body.solver_velocity_iterations = physics.solver_velocity_iterations
            entity = sapien.Entity()
            entity.name = f"jaw finger {'+x' if sign > 0 else '-x'}"
            entity.add_component(body)
            entity.set_pose(_sapien_pose(world.tcp_T() @ self.open_T(sign)))
            world.world.add_entity(entity)
            drive = physx.PhysxDriveComponent(body)
            drive.parent = hand
            drive.pose_in_parent = _sapien_pose(self.open_T(sign))
            drive.pose_in_child = _sapien_pose(np.eye(4))
            travel = spec.max_opening_m / 2.0
            if sign > 0:
                drive.set_limit_x(-travel, 0.0)
            else:
                drive.set_limit_x(0.0, travel)
            drive.set_limit_y(0.0, 0.0)  # every other axis locked
            drive.set_limit_z(0.0, 0.0)
            # The angular limits of SAPIEN's drive left the finger free to turn (a pyramid's face turned both fingers
            # by 23 degrees), so a stiff angular spring holds the finger square: 1e4 N m/rad turns it by 0.06 mrad
            # under a 40 N squeeze at its tip.
            drive.set_drive_property_slerp(config.turn_stiffness_nm_rad, 2.0 * math.sqrt(config.turn_stiffness_nm_rad * 1e-4), 1e6)
            drive.set_drive_property_x(0.0, c, force * world.timestep_s, "force")
            drive.set_drive_target(_sapien_pose(np.eye(4)))
            entity.add_component(drive)
            self.bodies.append(body)
            self.drives.append(drive)
            self.entities.append(entity)
        self.mass_kg = float(self.bodies[0].mass)
        self.inertia = np.asarray(self.bodies[0].inertia, dtype=np.float32).copy()
        self.scale = 1.0
        self.centre_m: float | None = None  # while squeezing: the fingers' midpoint along the TCP's x where they first rested
        self.command(close=False)

    def set_scale(self, scale: float) -> None:
        """Scale the fingers' mass, inertia and turning spring and the forces of `command` and `squeeze` by
        `scale` (0, 1] (1: the spec's fingers). Mass and forces scaled together keep every acceleration, so
        fingers scaled by m / m_ref move a light object of mass m as the spec's fingers move one of m_ref."""
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"finger scale must be in (0, 1], got {scale}")
        self.scale = float(scale)
        k = self.config.turn_stiffness_nm_rad * scale
        for body, drive in zip(self.bodies, self.drives):
            body.mass = self.mass_kg * scale
            body.inertia = (self.inertia * scale).astype(np.float32)
            drive.set_drive_property_slerp(k, 2.0 * math.sqrt(k * 1e-4 * scale), 1e6)

    def open_T(self, sign: float) -> np.ndarray:
        """(4, 4) pose of a finger's centre, open, in the TCP frame (fingertips at z = 0, palm at z = -D)."""
        T = np.eye(4)
        T[0, 3] = sign * (self.spec.max_opening_m / 2.0 + self.spec.finger_thickness_m / 2.0)
        T[2, 3] = -self.spec.finger_depth_m / 2.0
        return T

    def _finger_x(self, sign: float) -> float:
        """A finger's travel along the TCP's x from its open position, metres."""
        k = self.signs.index(sign)
        local = np.linalg.inv(_entity_T(self.hand_entity)) @ _entity_T(self.entities[k])
        return float(local[0, 3]) - float(self.open_T(sign)[0, 3])

    def squeeze(self) -> None:
        """Closed on something: each finger becomes a spring aiming `squeeze_m` past where it rests, reaching F
        there. The two fingers then press with F each and, unlike two free force-limited sliders, keep the
        object centred between them the way a real jaw's linkage does (a pair that drifts by d along the
        closing axis is pushed back by F d / squeeze_m). With `FingerConfig.squeeze_follows` the targets then
        follow the opening before every step (`follow`): squeeze_m inside each finger's face, symmetric about the
        midpoint where the fingers first rested, so the force stays F as an object narrows or settles between
        them, as a force-controlled jaw's does, and the centring is the same."""
        from biggrasp.scene.settle import _sapien_pose

        force = self.spec.grip_force_n * self.scale
        k = force / self.config.squeeze_m
        x = self._finger_centres()
        # Scaled fingers (objects under scale_below_kg) hold some 200 times their object's weight and keep their
        # anchored springs: following, they sank 0.5 mm into each side of a 0.6 g ball.
        self.centre_m = 0.5 * (x[0] + x[1]) if self.config.squeeze_follows and self.scale == 1.0 else None
        held = self.config.held_position_iterations
        for body in self.bodies:
            body.solver_position_iterations = self.config.solver_position_iterations if held is None else held
        for sign, drive in zip(self.signs, self.drives):
            target = np.eye(4)
            target[0, 3] = self._finger_x(sign) - sign * self.config.squeeze_m
            drive.set_drive_property_x(k, 2.0 * np.sqrt(k * self.bodies[0].mass), force * self.world.timestep_s, "force")
            drive.set_drive_target(_sapien_pose(target))
            drive.set_drive_velocity_target(np.zeros(3, dtype=np.float32), np.zeros(3, dtype=np.float32))

    def _finger_centres(self) -> list[float]:
        """Each finger's centre along the TCP's x, metres, in the order of `signs`."""
        return [self._finger_x(sign) + float(self.open_T(sign)[0, 3]) for sign in self.signs]

    def _follow_opening(self) -> None:
        """The squeezing springs' targets at the opening now: each finger's squeeze_m inside half the current
        distance between the finger centres, about the midpoint where they first rested."""
        from biggrasp.scene.settle import _sapien_pose

        x = self._finger_centres()
        half = 0.5 * (x[0] - x[1]) - self.config.squeeze_m
        for sign, drive in zip(self.signs, self.drives):
            target = np.eye(4)
            target[0, 3] = self.centre_m + sign * half - float(self.open_T(sign)[0, 3])
            drive.set_drive_target(_sapien_pose(target))

    def follow(self) -> None:
        """Move the hand to the TCP's pose over the next step (one step behind the arm: 0.4 mm at 0.1 m/s); while
        squeezing with `FingerConfig.squeeze_follows`, the springs' targets follow the opening."""
        from biggrasp.scene.settle import _sapien_pose

        self.hand.kinematic_target = _sapien_pose(self.world.tcp_T())
        if self.centre_m is not None:
            self._follow_opening()

    def command(self, close: bool) -> None:
        """Drive both fingers towards the centre (close) or against their open stops."""
        from biggrasp.scene.settle import _sapien_pose

        self.centre_m = None
        for body in self.bodies:
            body.solver_position_iterations = self.config.solver_position_iterations
        speed = self.config.closing_speed_m_s
        force = self.spec.grip_force_n if self.config.closing_force_n is None else min(self.spec.grip_force_n, self.config.closing_force_n)
        force *= self.scale
        for sign, drive in zip(self.signs, self.drives):
            direction = -sign if close else sign
            drive.set_drive_property_x(0.0, force / self.config.saturation_m_s, force * self.world.timestep_s, "force")
            drive.set_drive_target(_sapien_pose(np.eye(4)))
            drive.set_drive_velocity_target(np.array([direction * speed, 0.0, 0.0], dtype=np.float32), np.zeros(3, dtype=np.float32))
        for body in self.bodies:
            body.wake_up()

    def place_open(self) -> None:
        """Put the fingers open at the TCP as it is now, at rest (after the arm was set somewhere)."""
        from biggrasp.scene.settle import _sapien_pose

        self.command(close=False)
        tcp = self.world.tcp_T()
        self.hand_entity.set_pose(_sapien_pose(tcp))
        self.hand.kinematic_target = _sapien_pose(tcp)
        for sign, entity, body in zip(self.signs, self.entities, self.bodies):
            entity.set_pose(_sapien_pose(tcp @ self.open_T(sign)))
            body.linear_velocity = np.zeros(3, dtype=np.float32)
            body.angular_velocity = np.zeros(3, dtype=np.float32)

    def closed_monitor(self):
        """A `SimWorld.hold` monitor: "closed" once both fingers touch one object and have stopped closing
        (their opening shrank by less than `FingerConfig.stalled_m_s` over each of the last
        `FingerConfig.stalled_steps` steps), else ""."""
        last = [self.opening_m()]
        still = [0]
        limit = self.config.stalled_m_s * self.world.timestep_s

        def monitor() -> str:
            opening = self.opening_m()
            still[0] = still[0] + 1 if last[0] - opening < limit else 0
            last[0] = opening
            if still[0] < self.config.stalled_steps:
                return ""
            touching = self.touching()
            return "closed" if touching[0] & touching[1] - {0} else ""

        return monitor

    def opening_m(self) -> float:
        """Distance between the fingers' inner faces along the TCP's x, metres."""
        tcp_inv = np.linalg.inv(self.world.tcp_T())
        x = [float((tcp_inv @ _entity_T(e))[0, 3]) for e in self.entities]
        return abs(x[0] - x[1]) - self.spec.finger_thickness_m

    def in_path(self, margin_m: float = 0.002) -> list[int]:
        """Ids of the objects whose bounding box (in the TCP frame) meets the volume the fingers sweep from open
        to closed (within `margin_m`)."""
        spec = self.spec
        reach = np.array([spec.max_opening_m / 2.0 + spec.finger_thickness_m, spec.finger_width_m / 2.0]) + margin_m
        tcp_inv = np.linalg.inv(self.world.tcp_T())
        found = []
        for oid, body in self.world.bodies.items():
            T = tcp_inv @ body.T()
            local = body.model.mesh.vertices @ T[:3, :3].T + T[:3, 3]
            lo, hi = local.min(axis=0), local.max(axis=0)
            if np.all(lo[:2] <= reach) and np.all(hi[:2] >= -reach) and lo[2] <= margin_m and hi[2] >= -spec.finger_depth_m - margin_m:
                found.append(int(oid))
        return found

    def touching(self) -> list[set[int]]:
        """For each finger, the ids of the objects it touches now (within 0.5 mm, or pressing)."""
        owners = {b.entity.name: oid for oid, b in self.world.bodies.items()}
        mine = [e.name for e in self.entities]
        found: list[set[int]] = [set(), set()]
        for contact in self.world.world.get_contacts():
            if not any(p.separation <= 5e-4 or float(np.linalg.norm(p.impulse)) > 0.0 for p in contact.points):
                continue
            a, b = (x.entity.name for x in contact.bodies)
            for k, finger in enumerate(mine):
                other = b if a == finger else a if b == finger else None
                if other in owners:
                    found[k].add(owners[other])
        return found


def _entity_T(entity) -> np.ndarray:
    from biggrasp.scene.settle import _matrix

    return _matrix(entity.get_pose())


class JawExecutor:
    """The parallel jaw's fingers in the simulation (see the module docstring).

    Parameters
    ----------
    spec : the jaw's parameters (opening W, finger size, friction μ, squeeze F).
    config : how the fingers move.
    device : Warp device of the contact model (evaluated at the reached pose for the record).
    """

    def __init__(self, spec: JawSpec, config: FingerConfig | None = None, device: str = "cpu") -> None:
        from biggrasp.plugins.jaw.model import JawContactModel

        self.spec = spec
        self.config = config or FingerConfig()
        self.model = JawContactModel(spec, device)
        self.tool = jaw_tool(spec)
        self.fingers: JawFingers | None = None
        self._damped: tuple[int, float] | None = None  # (object id, its own angular damping) while squeezed

    def grasp(self, results: GraspResults, index: int) -> Grasp:
        """The label's grasp point and axis, the fingertips its depth below the point, x its closing axis."""
        return Grasp(
            point=np.asarray(results.poses.position[index], dtype=np.float64),
            approach=np.asarray(results.poses.approach[index], dtype=np.float64),
            depth_m=max(0.0, float(results.extras["depth_m"][index])),
            object_id=int(results.target[index]),
            closing_axis=np.asarray(results.poses.closing_axis[index], dtype=np.float64),
        )

    def prepare(self, world) -> None:
        self.fingers = JawFingers(world, self.spec, self.config)

    def finger_scale(self, world, object_ids) -> float:
        """The fingers' scale for gripping the lightest of `object_ids`: its mass over
        `FingerConfig.scale_below_kg`, at most 1 (1 for none, or with scaling off)."""
        limit = self.config.scale_below_kg
        masses = [float(world.bodies[oid].model.mass_kg) for oid in object_ids if oid in world.bodies]
        if limit is None or not masses:
            return 1.0
        return min(1.0, min(masses) / limit)

    def grip(self, world, pose: GraspPoses | None, depth_m: float) -> Grip:
        """Close the fingers at the reached pose `pose` (None: the TCP's). `depth_m` is not used: the simulated
        fingers close where the arm brought them, already `depth_m` past the grasp point (the contact model is
        evaluated at `pose` for the record only)."""
        from biggrasp.sim.executor import reached_pose

        if self.fingers is None or self.fingers.world is not world:
            raise ValueError("JawExecutor.grip on a world it was not prepared for (call prepare(world) first)")
        tcp = world.tcp_T()
        pose = reached_pose(tcp) if pose is None else pose
        result = self.model.evaluate(world.scene(), pose) if pose.approach[0, 2] > 0.0 else None
        row = {} if result is None else result.row(0)
        # A body resting in the pile is usually asleep, and a sleeping body's contacts with the closing fingers
        # never gave friction (the cube stayed on the table while the fingers slid up it): wake every object
        # within reach of the fingers before they close.
        reach = self.spec.max_opening_m + self.spec.finger_depth_m
        for body in world.bodies.values():
            if np.linalg.norm(body.centre_of_mass() - tcp[:3, 3]) < reach + 0.1:
                body.body.wake_up()
        # The fingers are put back exactly open at the TCP (they are there to within micrometres): after riding
        # an approach the fingers' contacts gave no friction at all (a 0.18 kg cube stayed on the table while
        # the fingers slid up it), re-seated they lift it as 2 mu F allows (tests/test_sim_jaw.py).
        self.fingers.place_open()
        # Light objects in the fingers' way: fingers and forces scaled down with the lightest (scale_below_kg).
        self.fingers.set_scale(self.finger_scale(world, self.fingers.in_path()))
        row["closing_scale"] = self.fingers.scale
        self.fingers.command(close=True)
        axis = tcp[:3, 2]

        def off_axis(oid: int) -> float:
            d = world.centre_of_mass(oid) - tcp[:3, 3]
            return float(np.linalg.norm(d - np.dot(d, axis) * axis))

        def squeeze() -> None:
            # The squeeze is scaled for the object both fingers rest on (the one nearest the TCP's axis); the
            # fingers are at rest, so changing their mass changes no momentum.
            touching = self.fingers.touching()
            both = sorted(touching[0] & touching[1] - {0})
            if both:
                held = min(both, key=off_axis)
                self.fingers.set_scale(self.finger_scale(world, [held]))
                self.damp(world, held)
            self.fingers.squeeze()

        # The fingers close gently and become springs squeezing with F once both have stopped on one object
        # (FingerConfig.squeeze_on_contact, closing_force_n).
        closed = world.hold(self.config.close_s, self.fingers.closed_monitor() if self.config.squeeze_on_contact else None)
        if closed:
            squeeze()
            world.hold(self.config.squeeze_settle_s)
        touching = self.fingers.touching()
        both = sorted(touching[0] & touching[1] - {0})
        row["opening_m"] = self.fingers.opening_m()
        row["finger_contacts"] = [sorted(t) for t in touching]
        if not both:
            return Grip(0, pose, result, reason=NO_GRIP, evaluation=row)
        if not closed:
            squeeze()
        row["squeeze_scale"] = self.fingers.scale
        # Several objects between the fingers: the one whose mass centre is nearest the TCP's axis.
        target = min(both, key=off_axis)
        for oid in touching[0] | touching[1]:
            if oid in world.bodies:
                world.bodies[oid].body.wake_up()
        relative = np.linalg.inv(tcp) @ world.object_T(target)
        weight = float(world.bodies[target].model.mass_kg) * STANDARD_GRAVITY_M_S2
        # The fingers squeeze with F times their scale: their friction holds at most 2 mu F times it.
        return Grip(target, pose, result, force_limit_n=self.spec.pull_force_n * self.fingers.scale, weight_n=weight, evaluation=row, handle=relative)

    def damp(self, world, object_id: int) -> None:
        """Give a light object (under `FingerConfig.scale_below_kg`) the fingers squeeze
        `FingerConfig.held_angular_damping_per_s` until `release`."""
        rate, limit = self.config.held_angular_damping_per_s, self.config.scale_below_kg
        self.undamp(world)
        if rate is None or limit is None or object_id not in world.bodies or world.bodies[object_id].model.mass_kg >= limit:
            return
        body = world.bodies[object_id].body
        self._damped = (object_id, float(body.angular_damping))
        body.angular_damping = rate

    def undamp(self, world) -> None:
        """The damped object (if any, and still in the world) back to its own angular damping."""
        if self._damped is not None:
            object_id, rate = self._damped
            if object_id in world.bodies:
                world.bodies[object_id].body.angular_damping = rate
            self._damped = None

    def holding(self, world, grip: Grip) -> bool:
        if grip.target not in world.bodies:
            return False
        centre = world.bodies[grip.target].model.centre_of_mass if self.config.slip_at_mass_centre else None
        distance, angle = pose_lag(world.tcp_T() @ grip.handle, world.object_T(grip.target), centre)
        return distance <= self.config.slip_tolerance_m and angle <= self.config.slip_tolerance_rad

    def release(self, world, grip: Grip | None) -> None:
        if self.fingers is not None and self.fingers.world is world:
            self.undamp(world)
            self.fingers.place_open()
            self.fingers.set_scale(1.0)


def jaw_executor(spec: JawSpec) -> JawExecutor:
    """The plugin's executor factory ``(spec) -> Executor``."""
    return JawExecutor(spec)
