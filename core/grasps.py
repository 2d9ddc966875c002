"""Grasp poses and what a contact model finds at them: the physical outcome quality metrics read.

Frames: every pose is a grasp frame in the world frame (metres). Its z axis is the approach axis a, a
unit vector pointing away from the surface towards the gripper (the gripper moves along -a to grasp;
a_z > 0 for grasps from above); its x axis is the gripper's own reference direction in the plane normal
to a (the closing axis of a parallel jaw; any direction for an axisymmetric pad or cup); y = z x x.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# The reference x axis of a frame: world x projected off the approach axis, or world y where |a_x| is
# at least this (world x nearly along a).
FRAME_SWITCH = 0.9


def approach_frames(approach: np.ndarray, yaw_rad: np.ndarray | float | None = None) -> np.ndarray:
    """Rotation matrices of grasp frames whose z axis is `approach`: (G, 3, 3) float64, columns x, y, z.

    x is world x projected off a (world y where |a_x| >= 0.9), normalised, then turned by `yaw_rad`
    (G,) about a; y = a x x. For a vertical approach and yaw 0 the frame is the world's. The z column is
    `approach` exactly as given (unit to 1e-4, not renormalised), so float32 axes survive the round trip.
    """
    a = np.asarray(approach, dtype=np.float64).reshape(-1, 3)
    norm = np.linalg.norm(a, axis=1)
    if np.any(~np.isfinite(norm)) or np.any(np.abs(norm - 1.0) > 1e-4):
        raise ValueError("approach axes must be finite unit vectors")
    e = np.where((np.abs(a[:, 0]) >= FRAME_SWITCH)[:, None], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    x = e - np.sum(e * a, axis=1)[:, None] * a
    x /= np.linalg.norm(x, axis=1)[:, None]
    y = _cross(a, x)
    if yaw_rad is not None:
        yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (len(a),))
        x, y = _turned(x, y, np.cos(yaw)[:, None], np.sin(yaw)[:, None])
    return np.stack([x, y, a], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (G, 3) arrays: `np.cross`'s products and differences (the same values bit for bit)
    without its axis handling, which costs more than the arithmetic for the few grasps a planner poses."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _turned(x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axes x, y turned about z = x × y by the angle of cosine c and sine s (broadcast)."""
    return c * x + s * y, -s * x + c * y


def turned_frames(frames: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Frames (G, 3, 3) with x and y turned about z by the angles of cosines `cos` (G,) and sines `sin` (G,):
    each value as `yawed_frames` gives it for the same frame, cosine and sine."""
    c, s = np.asarray(cos, dtype=np.float64)[:, None], np.asarray(sin, dtype=np.float64)[:, None]
    x, y = _turned(frames[:, :, 0], frames[:, :, 1], c, s)
    return np.stack([x, y, frames[:, :, 2]], axis=-1)


def yawed_frames(approach: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Every yaw of every approach axis: (P, K, 3, 3) float64, ``approach_frames(approach[p], yaw_rad[k])`` at
    [p, k], each value as that call gives it (the yaw-0 frame is made once per axis, each yaw's sine and
    cosine once)."""
    base = approach_frames(approach)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    c, s = np.cos(yaw)[None, :, None], np.sin(yaw)[None, :, None]
    x, y = _turned(base[:, None, :, 0], base[:, None, :, 1], c, s)
    return np.stack([x, y, np.broadcast_to(base[:, None, :, 2], x.shape)], axis=-1)


_SMALL_BATCH = 256


def orthonormality_error(rotation: np.ndarray) -> float:
    """The largest |R^T R - I| entry over rotations (G, 3, 3) float64.

    The six distinct entries of each symmetric R^T R as dot products of column pairs: the same sums as the
    whole batched product, without its nine-entry (G, 3, 3) temporaries (4-5 times faster for 1 M frames).
    """
    if len(rotation) <= _SMALL_BATCH:  # one product: fewer calls where calls, not arithmetic, take the time
        gram = np.einsum("gji,gjk->gik", rotation, rotation)
        return float(np.abs(gram - np.eye(3)).max()) if len(rotation) else 0.0
    worst = 0.0
    for i in range(3):
        for k in range(i, 3):
            dot = np.einsum("gj,gj->g", rotation[:, :, i], rotation[:, :, k])
            worst = max(worst, float(np.abs(dot - 1.0 if i == k else dot).max()))
    return worst


@dataclass(frozen=True)
class GraspPoses:
    """G grasp poses in the world frame.

    Attributes
    ----------
    position : (G, 3) float64, the grasp point, metres (for labels: the pixel's surface point).
    rotation : (G, 3, 3) float64, orthonormal, columns the frame's x, y and z = approach axes (module
        docstring).
    """

    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        p = np.ascontiguousarray(self.position, dtype=np.float64)
        R = np.ascontiguousarray(self.rotation, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or R.shape != (len(p), 3, 3):
            raise ValueError(f"position must be (G, 3) and rotation (G, 3, 3), got {p.shape} and {R.shape}")
        if not (np.isfinite(p).all() and np.isfinite(R).all()):
            raise ValueError("grasp poses must be finite")
        if len(p) and orthonormality_error(R) > 1e-4:
            raise ValueError("grasp rotations must be orthonormal")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def from_approach(cls, position: np.ndarray, approach: np.ndarray, yaw_rad: np.ndarray | float | None = None) -> "GraspPoses":
        """Poses at `position` (G, 3) with approach axes `approach` (G, 3), turned by `yaw_rad` about them."""
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        return cls(position, approach_frames(approach, yaw_rad).reshape(len(position), 3, 3))

    @classmethod
    def from_approach_yaws(cls, position: np.ndarray, approach: np.ndarray, yaw_rad: np.ndarray) -> "GraspPoses":
        """Every yaw `yaw_rad` (K,) at every position (P, 3) with approach axes `approach` (P, 3): P * K poses,
        position-major; the same poses as `from_approach` of the positions and axes repeated K times and the
        yaws tiled P times."""
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        frames = yawed_frames(approach, yaw_rad)
        return cls(np.repeat(position, frames.shape[1], axis=0), frames.reshape(-1, 3, 3))

    def __len__(self) -> int:
        return len(self.position)

    @property
    def approach(self) -> np.ndarray:
        """(G, 3) the approach axes a (frame z)."""
        return self.rotation[:, :, 2]

    @property
    def closing_axis(self) -> np.ndarray:
        """(G, 3) the frame x axes."""
        return self.rotation[:, :, 0]

    def matrices(self) -> np.ndarray:
        """(G, 4, 4) rigid transforms grasp frame -> world."""
        T = np.zeros((len(self), 4, 4))
        T[:, :3, :3] = self.rotation
        T[:, :3, 3] = self.position
        T[:, 3, 3] = 1.0
        return T

    def take(self, index: np.ndarray) -> "GraspPoses":
        return GraspPoses(self.position[index], self.rotation[index])


def frame_arrays(position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Grasp poses as contact kernels take them: (points, x axes, y axes, approach axes), each (G, 3) float32.

    Raises ValueError for shapes other than (G, 3) and (G, 3, 3), values that are not finite, or an approach
    axis that does not point up (a_z <= 0).
    """
    points = np.ascontiguousarray(position, dtype=np.float32)
    rotation = np.asarray(rotation, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3 or rotation.shape != (len(points), 3, 3):
        raise ValueError(f"points must be (G, 3) and rotations (G, 3, 3), got {points.shape} and {rotation.shape}")
    if not (np.isfinite(points).all() and np.isfinite(rotation).all()):
        raise ValueError("grasp poses must be finite")
    a = np.ascontiguousarray(rotation[:, :, 2])
    if len(a) and a[:, 2].min() <= 0:
        raise ValueError("approach axes must point up (a_z > 0)")
    return points, np.ascontiguousarray(rotation[:, :, 0]), np.ascontiguousarray(rotation[:, :, 1]), a


@dataclass(frozen=True)
class WrenchLimits:
    """The wrenches a grasp can apply to its target: a polytope in the grasp frame.

    A wrench u = (f_x, f_y, f_z, τ_x, τ_y, τ_z) the gripper applies to the object (N, N m), expressed in
    `frame` about `origin`, is available when ``A @ (u * scale) <= limit`` row by row.

    Attributes
    ----------
    A : (K, 6) float64, one row per linear constraint.
    limit : (K,) float64, the right-hand sides, or (G, K) where they differ per grasp.
    scale : (G, 6) float64, per-grasp factors applied to u first (e.g. 1 / lever arm for torques).
    origin : (G, 3) float64, world point the torques are taken about, metres.
    frame : (G, 3, 3) float64, the grasp frame (columns x, y, z in world).
    """

    A: np.ndarray
    limit: np.ndarray
    scale: np.ndarray
    origin: np.ndarray
    frame: np.ndarray

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=np.float64)
        limit = np.asarray(self.limit, dtype=np.float64)
        g = len(np.asarray(self.origin))
        scale = np.broadcast_to(np.asarray(self.scale, dtype=np.float64), (g, 6))
        if A.ndim != 2 or A.shape[1] != 6 or limit.shape not in ((A.shape[0],), (g, A.shape[0])):
            raise ValueError(f"A must be (K, 6) and limit (K,) or (G, K), got {A.shape} and {limit.shape}")
        origin = np.asarray(self.origin, dtype=np.float64)
        frame = np.asarray(self.frame, dtype=np.float64)
        if origin.shape != (g, 3) or frame.shape != (g, 3, 3):
            raise ValueError(f"origin must be (G, 3) and frame (G, 3, 3), got {origin.shape} and {frame.shape}")
        if not (np.isfinite(A).all() and np.isfinite(limit).all() and np.isfinite(scale).all() and np.isfinite(origin).all()):
            raise ValueError("wrench limits must be finite")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "limit", limit)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "frame", frame)

    def take(self, index: np.ndarray) -> "WrenchLimits":
        limit = self.limit if self.limit.ndim == 1 else self.limit[index]
        return WrenchLimits(self.A, limit, self.scale[index], self.origin[index], self.frame[index])

    def limits_of(self, start: int, stop: int) -> np.ndarray:
        """(stop - start, K) right-hand sides of grasps start..stop-1."""
        return np.broadcast_to(self.limit, (len(self.origin), len(self.A)))[start:stop]


@dataclass(frozen=True)
class GraspResults:
    """The physical outcome of G grasps, as a contact model's `evaluate` returns it.

    Attributes
    ----------
    poses : the poses evaluated.
    target : (G,) int32, the object the grasp holds: k >= 1 object k, 0 the table, -1 nothing.
    contact : (G,) bool, whether the gripper's holding mechanism engages (a cup or pad seals, jaw
        fingers close on two antipodal contacts).
    force_n : (G,) float32, the holding force along the approach axis, newtons.
    max_force_n : the largest `force_n` the gripper can produce at its spec, newtons.
    safety : the factor by which a grasp must exceed its load to count as holding (labels' ``holds``).
    wrench : the contact's available wrenches, or None for a gripper that models only `force_n`.
    extras : name -> (G, ...) array, the gripper's own outputs (forces per term, step, width...).
    extra_units : name -> unit of each extra.
    """

    poses: GraspPoses
    target: np.ndarray
    contact: np.ndarray
    force_n: np.ndarray
    max_force_n: float
    safety: float
    wrench: WrenchLimits | None = None
    extras: Mapping[str, np.ndarray] = field(default_factory=dict)
    extra_units: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = len(self.poses)
        for name, dtype in (("target", np.int32), ("contact", bool), ("force_n", np.float32)):
            array = np.asarray(getattr(self, name))
            if array.shape != (g,):
                raise ValueError(f"{name} must be ({g},), got {array.shape}")
            object.__setattr__(self, name, array.astype(dtype, copy=False))
        if self.wrench is not None and len(self.wrench.origin) != g:
            raise ValueError(f"wrench limits are for {len(self.wrench.origin)} grasps, expected {g}")
        for name, array in self.extras.items():
            if np.asarray(array).shape[:1] != (g,):
                raise ValueError(f"extra {name!r} must have G = {g} rows, got shape {np.asarray(array).shape}")
        if not (np.isfinite(self.max_force_n) and self.max_force_n > 0):
            raise ValueError(f"max_force_n must be finite and > 0, got {self.max_force_n}")
        object.__setattr__(self, "extras", dict(self.extras))  # copies (plain dicts, so results pickle to worker processes)
        object.__setattr__(self, "extra_units", dict(self.extra_units))

    def __len__(self) -> int:
        return len(self.poses)

    def take(self, index: np.ndarray) -> "GraspResults":
        """The results of the grasps `index` selects (an index or bool array)."""
        return GraspResults(
            poses=self.poses.take(index),
            target=self.target[index],
            contact=self.contact[index],
            force_n=self.force_n[index],
            max_force_n=self.max_force_n,
            safety=self.safety,
            wrench=None if self.wrench is None else self.wrench.take(index),
            extras={k: np.asarray(v)[index] for k, v in self.extras.items()},
            extra_units=self.extra_units,
        )

    def row(self, i: int) -> dict[str, Any]:
        """Grasp i as JSON-ready values: the common fields, then every extra."""
        out: dict[str, Any] = {
            "target": int(self.target[i]),
            "contact": bool(self.contact[i]),
            "force_n": float(self.force_n[i]),
            "position_m": [float(v) for v in self.poses.position[i]],
            "approach": [float(v) for v in self.poses.approach[i]],
            "closing_axis": [float(v) for v in self.poses.closing_axis[i]],
        }
        for name, values in self.extras.items():
            value = np.asarray(values)[i]
            out[name] = value.tolist() if np.ndim(value) else (bool(value) if value.dtype == bool else value.item())
        return out

    def equal(self, other: "GraspResults") -> list[str]:
        """The fields in which `other` differs from these results ([] when every array is equal)."""
        differ = [n for n in ("target", "contact", "force_n") if not np.array_equal(getattr(self, n), getattr(other, n))]
        if not np.array_equal(self.poses.position, other.poses.position) or not np.array_equal(self.poses.rotation, other.poses.rotation):
            differ.append("poses")
        if set(self.extras) != set(other.extras):
            differ.append("extras (names)")
        else:
            differ += [f"extras.{n}" for n in self.extras if not np.array_equal(self.extras[n], other.extras[n])]
        if (self.wrench is None) != (other.wrench is None):
            differ.append("wrench")
        elif self.wrench is not None:
            for n in ("A", "limit", "scale", "origin", "frame"):
                if not np.array_equal(getattr(self.wrench, n), getattr(other.wrench, n)):
                    differ.append(f"wrench.{n}")
        return differ
