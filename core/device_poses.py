"""Grasp poses on a Warp device as contact kernels read them, checked by the kernel threads that read them.

`upload_poses` hands the poses to the device as `GraspPoses` holds them, float64: no host pass converts them
to float32 or copies the frame's columns apart. On ``cpu`` the kernel reads the caller's arrays in place; on
``cuda`` each array crosses to the device in one copy. Thread g calls `read_pose`, which rounds pose g to
float32 (exactly the values `biggrasp.grasps.frame_arrays` gives the NumPy references) and checks it as
`frame_arrays` does: every value finite after rounding, the approach axis pointing up (a_z > 0). A thread
whose pose fails writes its index into the pose arrays' ``bad`` slots (the smallest index wins) and
computes nothing more; `DevicePoses.check`, called once the launch is done, raises the ValueError that
`frame_arrays` raises, naming the first bad pose.

`upload_yaw_poses` hands over every yaw of every point instead (a label's poses): the points and their yaw-0
frames once, the yaws' cosines and sines; thread g turns its point's frame by its yaw (`yaw_frame`, the float64
values `biggrasp.grasps.yawed_frames` gives) and `read_yaw_pose` rounds and checks it as `read_pose` does. The
host then makes 1 / K of the frames and copies 1 / K of the poses to the device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

# Slots of `PoseArrays.bad`: the first pose that is not finite, the first whose approach points down.
BAD_FINITE = 0
BAD_DOWN = 1
_BAD_FINITE = wp.constant(BAD_FINITE)
_BAD_DOWN = wp.constant(BAD_DOWN)


@wp.struct
class PoseArrays:
    """G poses on a device: positions (G,) vec3d, metres, world; rotations (G,) mat33d, columns x, y and the
    approach axis a; bad (2,) int32, the smallest index of a pose failing each check (G where none does)."""

    position: wp.array(dtype=wp.vec3d)
    rotation: wp.array(dtype=wp.mat33d)
    bad: wp.array(dtype=wp.int32)


@wp.struct
class YawPoseArrays:
    """G = P K poses on a device, every yaw of every point, point-major (pose g: point g // K, yaw g % K):
    positions (P,) vec3d, metres, world; frames (P,) mat33d, each point's yaw-0 frame (columns x, y, a); cos,
    sin (K,) float64 of the yaws; bad (2,) int32 as `PoseArrays`'."""

    position: wp.array(dtype=wp.vec3d)
    frame: wp.array(dtype=wp.mat33d)
    cos: wp.array(dtype=wp.float64)
    sin: wp.array(dtype=wp.float64)
    bad: wp.array(dtype=wp.int32)


@wp.func
def _checked(bad: wp.array(dtype=wp.int32), g: int, position: wp.vec3d, rotation: wp.mat33d):
    """`read_pose`'s rounding and checks of pose g given in float64."""
    r = wp.mat33(rotation)
    p = wp.vec3(position)
    x = wp.vec3(r[0, 0], r[1, 0], r[2, 0])
    y = wp.vec3(r[0, 1], r[1, 1], r[2, 1])
    a = wp.vec3(r[0, 2], r[1, 2], r[2, 2])
    ok = int(1)
    if not (wp.isfinite(p) and wp.isfinite(r)):
        wp.atomic_min(bad, _BAD_FINITE, g)
        ok = 0
    elif a[2] <= 0.0:
        wp.atomic_min(bad, _BAD_DOWN, g)
        ok = 0
    return p, x, y, a, ok


@wp.func
def read_pose(poses: PoseArrays, g: int):
    """(point, x axis, y axis, approach axis, ok) of pose g in float32; ok is 0 for a pose that fails its
    checks, whose index is then recorded in ``poses.bad``."""
    p, x, y, a, ok = _checked(poses.bad, g, poses.position[g], poses.rotation[g])
    return p, x, y, a, ok


@wp.func
def yaw_frame(poses: YawPoseArrays, g: int):
    """Pose g's frame (mat33d): its point's yaw-0 frame with x and y turned about a by its yaw, each entry as
    `biggrasp.grasps.yawed_frames` computes it (c x + s y, (-s) x + c y in float64)."""
    k = poses.cos.shape[0]
    b = poses.frame[g // k]
    c = poses.cos[g % k]
    s = poses.sin[g % k]
    ms = -s
    return wp.mat33d(
        c * b[0, 0] + s * b[0, 1], ms * b[0, 0] + c * b[0, 1], b[0, 2],
        c * b[1, 0] + s * b[1, 1], ms * b[1, 0] + c * b[1, 1], b[1, 2],
        c * b[2, 0] + s * b[2, 1], ms * b[2, 0] + c * b[2, 1], b[2, 2],
    )


@wp.func
def read_yaw_pose(poses: YawPoseArrays, g: int):
    """`read_pose` of pose g of every yaw of every point: (point, x, y, approach axis, ok) in float32."""
    p, x, y, a, ok = _checked(poses.bad, g, poses.position[g // poses.cos.shape[0]], yaw_frame(poses, g))
    return p, x, y, a, ok


@dataclass(frozen=True)
class DevicePoses:
    """Poses uploaded by `upload_poses`: the kernel argument and how many there are."""

    arrays: PoseArrays | YawPoseArrays
    count: int

    def check(self) -> None:
        """Raise ValueError for the first pose a finished launch found bad: not finite, or pointing down.

        Non-finite poses are reported before poses pointing down, as `frame_arrays` reports them.
        """
        if not self.count:
            return
        bad = self.arrays.bad.numpy()
        if bad[BAD_FINITE] < self.count:
            raise ValueError(f"grasp poses must be finite (pose {bad[BAD_FINITE]} of {self.count} is not)")
        if bad[BAD_DOWN] < self.count:
            raise ValueError(f"approach axes must point up (a_z > 0; pose {bad[BAD_DOWN]} of {self.count} has a_z <= 0)")


def upload_yaw_poses(position: np.ndarray, frames: np.ndarray, yaw_rad: np.ndarray, device: str) -> DevicePoses:
    """Every yaw of every point for a contact kernel on `device` (`YawPoseArrays`): P K poses, made and checked
    by the kernel's threads, the same poses `biggrasp.grasps.GraspPoses.from_approach_yaws` makes on the host.

    Parameters
    ----------
    position : (P, 3) world grasp points, metres.
    frames : (P, 3, 3) each point's yaw-0 frame (`biggrasp.grasps.approach_frames` of its approach axis).
    yaw_rad : (K,) the yaws, radians.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    frames = np.ascontiguousarray(frames, dtype=np.float64)
    yaw = np.ascontiguousarray(yaw_rad, dtype=np.float64)
    if position.ndim != 2 or position.shape[1] != 3 or frames.shape != (len(position), 3, 3) or yaw.ndim != 1 or not len(yaw):
        raise ValueError(f"points must be (P, 3), frames (P, 3, 3) and yaws (K,) with K >= 1, got {position.shape}, {frames.shape} and {yaw.shape}")
    n = len(position) * len(yaw)
    arrays = YawPoseArrays()
    arrays.position = wp.array(position, dtype=wp.vec3d, device=device, copy=False)
    arrays.frame = wp.array(frames, dtype=wp.mat33d, device=device, copy=False)
    arrays.cos = wp.array(np.cos(yaw), dtype=wp.float64, device=device)
    arrays.sin = wp.array(np.sin(yaw), dtype=wp.float64, device=device)
    arrays.bad = wp.full(2, n, dtype=wp.int32, device=device)
    return DevicePoses(arrays=arrays, count=n)


def upload_poses(position: np.ndarray, rotation: np.ndarray, device: str) -> DevicePoses:
    """Poses for a contact kernel on `device`, their values checked by the kernel (module docstring).

    Parameters
    ----------
    position : (G, 3) world grasp points, metres; float64 C-contiguous arrays are used as they are.
    rotation : (G, 3, 3) grasp frames, columns x, y and the unit approach axis a.
    device : Warp device, ``"cpu"`` or ``"cuda[:N]"``.

    Raises ValueError for shapes other than (G, 3) and (G, 3, 3), as `frame_arrays` does.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    rotation = np.ascontiguousarray(rotation, dtype=np.float64)
    if position.ndim != 2 or position.shape[1] != 3 or rotation.shape != (len(position), 3, 3):
        raise ValueError(f"points must be (G, 3) and rotations (G, 3, 3), got {position.shape} and {rotation.shape}")
    n = len(position)
    arrays = PoseArrays()
    arrays.position = wp.array(position, dtype=wp.vec3d, device=device, copy=False)
    arrays.rotation = wp.array(rotation, dtype=wp.mat33d, device=device, copy=False)
    arrays.bad = wp.full(2, n, dtype=wp.int32, device=device)
    return DevicePoses(arrays=arrays, count=n)


def no_poses(device: str) -> PoseArrays:
    """Empty `PoseArrays` on `device`: the unused pose input of a kernel that reads either kind (a flag says which)."""
    return upload_poses(np.zeros((0, 3)), np.zeros((0, 3, 3)), device).arrays


def no_yaw_poses(device: str) -> YawPoseArrays:
    """Empty `YawPoseArrays` on `device` (see `no_poses`)."""
    return upload_yaw_poses(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(1), device).arrays
