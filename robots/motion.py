"""The motions of a pick: pose targets, straight-line and joint-space segments, time parametrisation.

A grasp is a point O on the surface (world, metres) and an approach axis a (unit, pointing away from the
object; the gripper moves along -a onto it) with a gripping depth s: the TCP goes to

- pre-grasp: O + d a (d = `pregrasp_distance_m`), TCP z = -a, the rotation about the tool axis free;
- grip: O - s a, the pre-grasp's rotation, along the straight line from the pre-grasp;
- lift: the pose reached at the grip, raised by `lift_height_m` along world +z, same rotation.

Every segment is a `Trajectory`: joint waypoints on a path parametrised by s in [0, 1] and a duration,
timed by a minimum-jerk profile (zero velocity and acceleration at both ends) made long enough that no
joint exceeds `speed_fraction` of its datasheet velocity limit. Straight-line segments are solved by IK
every `waypoint_spacing_m`, each from the last, so the arm's configuration changes continuously.
Nothing here raises for a target the arm cannot reach or a path that collides: the planners return a
`MotionFailure` naming the stage and the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.robots.collision import Contact, SceneCollision
from biggrasp.robots.kinematics import ArmKinematics

UNREACHABLE = "unreachable"
COLLISION = "collision on approach"


class MotionConfig(Config):
    """Distances and speeds of a pick's motions (SI units)."""

    pregrasp_distance_m: float = Field(0.10, ge=0.0, le=0.5, description="pre-grasp stand-off along the approach axis, metres")
    approach_speed_m_s: float = Field(0.10, gt=0.0, le=2.0, description="peak TCP speed approaching the grasp, m/s")
    lift_height_m: float = Field(0.10, gt=0.0, le=0.5, description="lift along world +z after the grip, metres")
    lift_speed_m_s: float = Field(0.10, gt=0.0, le=2.0, description="peak TCP speed of the lift, m/s")
    speed_fraction: float = Field(0.8, gt=0.0, le=1.0, description="joint speeds stay within this share of the datasheet limits")
    waypoint_spacing_m: float = Field(0.005, gt=1e-4, le=0.05, description="IK waypoints along straight segments, metres")
    max_joint_step_rad: float = Field(0.1, gt=0.0, le=1.0, description="largest joint change between neighbouring waypoints of a straight segment (more: a flip through a singularity)")
    check_step_rad: float = Field(0.05, gt=0.0, le=1.0, description="joint-space moves are checked for collisions at least this often, radians of the joint that moves most")
    min_duration_s: float = Field(0.2, gt=0.0, le=10.0, description="shortest segment, seconds")


@dataclass(frozen=True)
class Trajectory:
    """A joint path timed by a minimum-jerk profile.

    Attributes
    ----------
    waypoints : (K, 7) float64 radians at path parameter s_k = k / (K - 1).
    duration_s : seconds from the first waypoint to the last.
    """

    waypoints: np.ndarray
    duration_s: float

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q (7,) radians, dq/dt (7,) rad/s) at time t seconds (clamped to [0, duration])."""
        T = self.duration_s
        tau = min(max(t / T, 0.0), 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = (30.0 * tau * tau * (1.0 - tau) ** 2) / T
        n = len(self.waypoints) - 1
        x = s * n
        k = min(int(x), n - 1)
        frac = x - k
        dq_ds = (self.waypoints[k + 1] - self.waypoints[k]) * n
        return self.waypoints[k] + frac * (self.waypoints[k + 1] - self.waypoints[k]), dq_ds * ds

    @property
    def end(self) -> np.ndarray:
        return self.waypoints[-1]


def timed(waypoints: np.ndarray, velocity_limits: np.ndarray, *, speed_fraction: float, min_duration_s: float, at_least_s: float = 0.0) -> Trajectory:
    """The waypoints timed so that no joint exceeds `speed_fraction` x its limit (rad/s).

    The minimum-jerk profile's peak of ds/dt is 1.875 / T, so a segment whose largest joint change per
    unit of s is g_i needs T >= 1.875 g_i / v_i.
    """
    waypoints = np.asarray(waypoints, dtype=np.float64)
    if len(waypoints) == 1:
        waypoints = np.vstack([waypoints, waypoints])
    n = len(waypoints) - 1
    slope = np.abs(np.diff(waypoints, axis=0)).max(axis=0) * n
    need = float(np.max(1.875 * slope / (speed_fraction * velocity_limits)))
    return Trajectory(waypoints, max(need, min_duration_s, at_least_s))


@dataclass(frozen=True)
class MotionFailure:
    """Why a motion cannot be made: ``reason`` is `UNREACHABLE` or `COLLISION`, ``stage`` the motion
    (``pre-grasp``, ``approach``, ``lift``), ``detail`` a sentence, ``contacts`` what touched."""

    reason: str
    stage: str
    detail: str
    contacts: tuple[Contact, ...] = ()


@dataclass(frozen=True)
class ApproachPlan:
    """The motions from the current configuration to the grip.

    Attributes
    ----------
    to_pregrasp : joint-space move to the pre-grasp configuration.
    approach : straight line from the pre-grasp to the grip pose.
    pregrasp_T, grip_T : (4, 4) TCP targets in the base frame.
    planning_s : wall time spent, seconds.
    """

    to_pregrasp: Trajectory
    approach: Trajectory
    pregrasp_T: np.ndarray
    grip_T: np.ndarray
    planning_s: float = 0.0
    notes: dict = field(default_factory=dict)


def tool_pose(position: np.ndarray, tool_z: np.ndarray) -> np.ndarray:
    """(4, 4) pose at `position` (3,) whose z axis is the unit `tool_z` (3,); x, y completed (x towards
    the frame's -x projection where possible, so a downward tool keeps the flange's x along the world's -x)."""
    z = np.asarray(tool_z, dtype=np.float64)
    z = z / np.linalg.norm(z)
    ref = np.array([-1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - np.dot(ref, z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, position
    return T


def straight_line(kinematics: ArmKinematics, q_start: np.ndarray, T_start: np.ndarray, T_end: np.ndarray, config: MotionConfig, stage: str) -> np.ndarray | MotionFailure:
    """(K, 7) IK waypoints moving the TCP from T_start to T_end's position with T_start's rotation, or why not."""
    distance = float(np.linalg.norm(T_end[:3, 3] - T_start[:3, 3]))
    count = max(2, int(np.ceil(distance / config.waypoint_spacing_m)) + 1)
    path = [np.asarray(q_start, dtype=np.float64)]
    for s in np.linspace(0.0, 1.0, count)[1:]:
        T = T_start.copy()
        T[:3, 3] = (1.0 - s) * T_start[:3, 3] + s * T_end[:3, 3]
        result = kinematics.solve(T, path[-1])
        if not result.success:
            return MotionFailure(UNREACHABLE, stage, f"the straight {stage} leaves the workspace {s * distance * 1000:.0f} mm along: {result.reason}")
        jump = float(np.max(np.abs(result.q - path[-1])))
        if jump > config.max_joint_step_rad:
            return MotionFailure(UNREACHABLE, stage, f"the straight {stage} needs a joint to jump {jump:.2f} rad {s * distance * 1000:.0f} mm along (a singularity or a joint limit)")
        path.append(result.q)
    return np.array(path)


def plan_approach(
    kinematics: ArmKinematics,
    collision: SceneCollision | None,
    q_now: np.ndarray,
    base_T: np.ndarray,
    grasp_point: np.ndarray,
    approach_axis: np.ndarray,
    depth_m: float,
    target_id: int,
    config: MotionConfig,
    closing_axis: np.ndarray | None = None,
) -> ApproachPlan | MotionFailure:
    """The move to the pre-grasp and the straight approach to the grip, collision-checked.

    Parameters
    ----------
    kinematics : arm and tool.
    collision : the scene at its current state (None: no checks).
    q_now : (7,) current joint angles, radians.
    base_T : (4, 4) base -> world.
    grasp_point : (3,) O, world metres.
    approach_axis : (3,) unit a, world, pointing away from the surface (the tool moves along -a).
    depth_m : s >= 0, how far past O the TCP goes at the grip.
    target_id : the object to be gripped (>= 1): the tool may touch it only beyond O (the table never).
    closing_axis : (3,) unit, world, perpendicular to a: the TCP's x axis at the grip (a parallel jaw's
        closing axis; its reverse is tried too, the jaw being symmetric), or None when the rotation about
        the tool axis is free (an axisymmetric pad).

    The joint-space move and the approach down to O are checked against every object and the table;
    from O to the grip the target is left out (the pad wraps it there).
    """
    import time

    t0 = time.perf_counter()
    world_to_base = np.linalg.inv(base_T)
    a = np.asarray(approach_axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    O = np.asarray(grasp_point, dtype=np.float64)
    Rb = world_to_base[:3, :3]
    pre_T = tool_pose(world_to_base[:3, :3] @ (O + config.pregrasp_distance_m * a) + world_to_base[:3, 3], -(Rb @ a))
    if closing_axis is None:
        pre = kinematics.solve(pre_T, q_now, axis_only=True)
    else:
        x = Rb @ np.asarray(closing_axis, dtype=np.float64)
        z = pre_T[:3, 2]
        x = x - np.dot(x, z) * z
        x /= np.linalg.norm(x)
        for sign in (1.0, -1.0):
            pre_T[:3, 0], pre_T[:3, 1] = sign * x, np.cross(z, sign * x)
            pre = kinematics.solve(pre_T, q_now)
            if pre.success:
                break
    if not pre.success:
        return MotionFailure(UNREACHABLE, "pre-grasp", pre.reason)
    pre_T = kinematics.tcp_pose(pre.q)
    grip_T = pre_T.copy()
    grip_T[:3, 3] = pre_T[:3, 3] + (config.pregrasp_distance_m + depth_m) * pre_T[:3, 2]  # along the tool's z = -a
    line = straight_line(kinematics, pre.q, pre_T, grip_T, config, "approach")
    if isinstance(line, MotionFailure):
        return line
    limits = kinematics.limits.velocity
    joint_path = _joint_path(np.asarray(q_now, dtype=np.float64), pre.q, config.check_step_rad)
    if collision is not None:
        hit = collision.first_contact(joint_path)
        if hit is not None:
            return MotionFailure(COLLISION, "pre-grasp", f"the move to the pre-grasp touches {_names(hit[1])}", tuple(hit[1]))
        total = config.pregrasp_distance_m + depth_m
        for k, q in enumerate(line):
            along = total * k / (len(line) - 1)
            ignore = (target_id,) if target_id >= 1 and along > config.pregrasp_distance_m + 1e-9 else ()
            found = collision.contacts(q, ignore)
            if found:
                return MotionFailure(COLLISION, "approach", f"the approach touches {_names(found)} {along * 1000:.0f} mm from the pre-grasp", tuple(found))
    to_pre = timed(joint_path[[0, -1]], limits, speed_fraction=config.speed_fraction, min_duration_s=config.min_duration_s)
    length = config.pregrasp_distance_m + depth_m
    approach = timed(line, limits, speed_fraction=config.speed_fraction, min_duration_s=config.min_duration_s, at_least_s=1.875 * length / config.approach_speed_m_s)
    return ApproachPlan(to_pregrasp=to_pre, approach=approach, pregrasp_T=pre_T, grip_T=grip_T, planning_s=time.perf_counter() - t0)


def plan_lift(kinematics: ArmKinematics, q_now: np.ndarray, config: MotionConfig, base_T: np.ndarray) -> Trajectory | MotionFailure:
    """Straight up by `lift_height_m` (world +z) from the TCP pose at q_now, keeping its rotation."""
    start = kinematics.tcp_pose(q_now)
    up = np.linalg.inv(base_T)[:3, :3] @ np.array([0.0, 0.0, config.lift_height_m])
    end = start.copy()
    end[:3, 3] += up
    line = straight_line(kinematics, q_now, start, end, config, "lift")
    if isinstance(line, MotionFailure):
        return line
    return timed(line, kinematics.limits.velocity, speed_fraction=config.speed_fraction, min_duration_s=config.min_duration_s, at_least_s=1.875 * config.lift_height_m / config.lift_speed_m_s)


def _joint_path(q0: np.ndarray, q1: np.ndarray, step: float) -> np.ndarray:
    count = max(2, int(np.ceil(np.max(np.abs(q1 - q0)) / step)) + 1)
    return np.linspace(q0, q1, count)


def _names(contacts) -> str:
    return ", ".join(f"{c.link} / {'the table' if c.object_id == 0 else f'object {c.object_id}'}" for c in contacts)
