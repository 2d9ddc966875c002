"""Foxglove well-known protobuf messages built from NumPy arrays, validated at entry.

Every builder checks shapes and dtypes and raises `RecordError` saying what was expected and what came.
Images are written little-endian with tightly packed rows (``step = bytes per pixel * width``), which is
what Foxglove assumes for ``foxglove.RawImage``. Poses are rigid (4, 4) matrices; rotations become unit
quaternions ``(x, y, z, w)`` with ``w >= 0``.
"""

from __future__ import annotations

import math

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from biggrasp.errors import RecordError

ROTATION_TOLERANCE = 1e-6
"""Largest allowed deviation of ``R.T @ R`` from identity (and of the last pose row from [0, 0, 0, 1]);
loose enough for float32 poses, tight enough to catch a scaled or sheared matrix."""


def describe(value: Any) -> str:
    """``"float64 array of shape (3, 3)"`` or the type name, for error messages."""
    if isinstance(value, np.ndarray):
        return f"{value.dtype} array of shape {value.shape}"
    return type(value).__name__


def check_array(name: str, value: Any, shape: tuple[int | None, ...], kinds: str, expected: str) -> np.ndarray:
    """Return ``value`` as an ndarray after checking its shape and dtype kind.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array-like
        Lists are accepted and converted; an ndarray is used as is (no copy).
    shape : tuple of int or None
        Expected shape; ``None`` matches any length (at least 1).
    kinds : str
        Accepted ``dtype.kind`` letters, e.g. ``"f"`` or ``"iu"``.
    expected : str
        What the caller should pass, e.g. ``"(H, W) float32 depth in metres"``.
    """
    array = value if isinstance(value, np.ndarray) else np.asarray(value)
    ok_shape = array.ndim == len(shape) and all(
        (want is None and got >= 1) or got == want for want, got in zip(shape, array.shape)
    )
    if not ok_shape or array.dtype.kind not in kinds:
        raise RecordError(f"{name}: expected {expected}, got {describe(value)}")
    return array


def timestamp(time_ns: int) -> Timestamp:
    """Nanoseconds since the Unix epoch as a protobuf ``Timestamp``."""
    return Timestamp(seconds=time_ns // 1_000_000_000, nanos=time_ns % 1_000_000_000)


def _raw_image(pixels: np.ndarray, encoding: str, frame_id: str, time_ns: int) -> RawImage:
    height, width = pixels.shape[:2]
    packed = np.ascontiguousarray(pixels)
    return RawImage(
        timestamp=timestamp(time_ns),
        frame_id=frame_id,
        width=width,
        height=height,
        encoding=encoding,
        step=packed.strides[0],
        data=packed.tobytes(),
    )


def depth_image(depth: np.ndarray, *, frame_id: str, time_ns: int) -> RawImage:
    """``depth`` : (H, W) float32, metres along the optical axis -> RawImage ``32FC1``, bit for bit."""
    depth = check_array("depth", depth, (None, None), "f", "(H, W) float32 depth in metres")
    if depth.dtype.itemsize != 4:
        raise RecordError(f"depth: expected (H, W) float32 depth in metres, got {describe(depth)}")
    return _raw_image(depth.astype("<f4", copy=False), "32FC1", frame_id, time_ns)


def mask_image(mask: np.ndarray, *, frame_id: str, time_ns: int) -> RawImage:
    """``mask`` : (H, W) bool -> RawImage ``mono8`` with 0 for False and 255 for True."""
    mask = check_array("mask", mask, (None, None), "b", "(H, W) bool mask")
    return _raw_image(mask.astype(np.uint8) * np.uint8(255), "mono8", frame_id, time_ns)


def ids_image(ids: np.ndarray, *, frame_id: str, time_ns: int) -> RawImage:
    """``ids`` : (H, W) integer in [0, 65535] (e.g. object ids, 0 = background) -> RawImage ``16UC1``."""
    ids = check_array("ids", ids, (None, None), "iu", "(H, W) integer ids in [0, 65535]")
    low, high = int(ids.min()), int(ids.max())
    if low < 0 or high > 65535:
        raise RecordError(f"ids: values must lie in [0, 65535] to fit 16UC1, got range [{low}, {high}]")
    return _raw_image(ids.astype("<u2", copy=False), "16UC1", frame_id, time_ns)


def rgb_image(rgb: np.ndarray, *, frame_id: str, time_ns: int) -> RawImage:
    """``rgb`` : (H, W, 3) uint8 -> RawImage ``rgb8``."""
    rgb = check_array("rgb", rgb, (None, None, 3), "u", "(H, W, 3) uint8 colour image")
    if rgb.dtype != np.uint8:
        raise RecordError(f"rgb: expected (H, W, 3) uint8 colour image, got {describe(rgb)}")
    return _raw_image(rgb, "rgb8", frame_id, time_ns)


def camera_calibration(K: np.ndarray, *, width: int, height: int, frame_id: str, time_ns: int) -> CameraCalibration:
    """Pinhole intrinsics without distortion as ``foxglove.CameraCalibration``.

    Parameters
    ----------
    K : (3, 3) float
        Intrinsic matrix in pixels, row-major.
    width, height : int
        Image size in pixels, positive.

    Notes
    -----
    ``P = [K | 0]`` (a monocular camera), ``R`` = identity, ``distortion_model = "plumb_bob"`` with
    ``D = [0, 0, 0, 0, 0]``.
    """
    K = check_array("K", K, (3, 3), "fiu", "(3, 3) intrinsic matrix in pixels").astype(np.float64)
    if not np.all(np.isfinite(K)):
        raise RecordError(f"K: expected finite values, got {K.tolist()}")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise RecordError(f"{name}: expected a positive int of pixels, got {value!r}")
    P = np.hstack([K, np.zeros((3, 1))])
    return CameraCalibration(
        timestamp=timestamp(time_ns),
        frame_id=frame_id,
        width=int(width),
        height=int(height),
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=K.ravel().tolist(),
        R=np.eye(3).ravel().tolist(),
        P=P.ravel().tolist(),
    )


def check_pose(name: str, T: Any) -> np.ndarray:
    """Return ``T`` as a (4, 4) float64 rigid transform, or raise `RecordError`."""
    T = check_array(name, T, (4, 4), "fiu", "(4, 4) rigid transform").astype(np.float64)
    if not np.all(np.isfinite(T)):
        raise RecordError(f"{name}: expected finite values, got {T.tolist()}")
    R = T[:3, :3]
    bottom_error = float(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max())
    ortho_error = float(np.abs(R.T @ R - np.eye(3)).max())
    if bottom_error > ROTATION_TOLERANCE or ortho_error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0.0:
        raise RecordError(
            f"{name}: expected a rigid transform (orthonormal rotation with det +1, last row [0, 0, 0, 1]), "
            f"got |R^T R - I| = {ortho_error:.3g}, det R = {np.linalg.det(R):.6g}, last row {T[3].tolist()}"
        )
    return T


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to unit quaternion.

    Parameters
    ----------
    R : (3, 3) float
        Proper rotation matrix.

    Returns
    -------
    (4,) float64
        ``(x, y, z, w)`` with ``w >= 0``.

    Notes
    -----
    Shepperd's method: the quaternion component of largest magnitude is computed from the matching
    diagonal combination, so the division is well conditioned for every rotation, including the
    180-degree rotations where the trace formula divides by zero.
    """
    R = np.asarray(R, dtype=np.float64)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    candidates = (trace, R[0, 0], R[1, 1], R[2, 2])
    largest = int(np.argmax(candidates))
    if largest == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif largest == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif largest == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    quat = np.asarray(q) / np.linalg.norm(q)
    return -quat if quat[3] < 0.0 else quat


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` to a (3, 3) float64 rotation matrix (normalised first)."""
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)  # four numbers: plain floats, not a NumPy reduction per pose
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform_to_matrix(msg: Any) -> np.ndarray:
    """A decoded ``foxglove.FrameTransform`` (translation, rotation) or ``foxglove.Pose``
    (position, orientation) as a (4, 4) float64 matrix."""
    if hasattr(msg, "translation"):
        t, q = msg.translation, msg.rotation
    else:
        t, q = msg.position, msg.orientation
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix([q.x, q.y, q.z, q.w])
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def _pose(T: np.ndarray) -> Pose:
    x, y, z, w = matrix_to_quaternion(T[:3, :3])
    return Pose(
        position=Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def frame_transforms(transforms: Sequence[tuple[str, str, np.ndarray]], *, time_ns: int) -> FrameTransforms:
    """``(parent_frame, child_frame, T)`` triples, ``T`` (4, 4) the pose of child in parent (metres),
    as one ``foxglove.FrameTransforms``."""
    msg = FrameTransforms()
    for index, item in enumerate(transforms):
        if not (isinstance(item, tuple) and len(item) == 3 and isinstance(item[0], str) and isinstance(item[1], str)):
            raise RecordError(f"transforms[{index}]: expected (parent_frame, child_frame, T), got {item!r}")
        parent, child, T = item
        pose = _pose(check_pose(f"transforms[{index}] ({parent} -> {child})", T))
        msg.transforms.append(
            FrameTransform(
                timestamp=timestamp(time_ns),
                parent_frame_id=parent,
                child_frame_id=child,
                translation=pose.position,
                rotation=pose.orientation,
            )
        )
    return msg


def pose_transforms(parent: str, children: Sequence[str], poses: Any, *, time_ns: int) -> FrameTransforms:
    """Frames given as positions and quaternions, as one ``foxglove.FrameTransforms``.

    Parameters
    ----------
    parent : str
        The frame every pose is in.
    children : sequence of str
        F frame names.
    poses : (F, 7) float
        ``x, y, z`` (metres) and the unit quaternion ``qx, qy, qz, qw`` of each child in `parent`; the
        quaternion is normalised here (a simulator's float32 quaternions are unit to about 1e-7).

    Cheaper than `frame_transforms` for many frames: no rotation matrix is checked or converted.
    """
    poses = check_array("poses", poses, (len(children), 7), "fiu", "(F, 7) positions and quaternions").astype(np.float64)
    if not np.all(np.isfinite(poses)):
        raise RecordError("poses: expected finite values")
    norms = np.sqrt(poses[:, 3] ** 2 + poses[:, 4] ** 2 + poses[:, 5] ** 2 + poses[:, 6] ** 2)
    off = np.abs(norms - 1.0) > ROTATION_TOLERANCE
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise RecordError(f"poses[{k}] ({parent} -> {children[k]}): expected a unit quaternion, its norm is {norms[k]:.6g}")
    poses[:, 3:] /= norms[:, None]
    seconds, nanos = divmod(time_ns, 1_000_000_000)
    msg = FrameTransforms()
    for child, (x, y, z, qx, qy, qz, qw) in zip(children, poses.tolist()):
        if not isinstance(child, str):
            raise RecordError(f"children: expected frame names, got {child!r}")
        t = msg.transforms.add()  # fields set in place: about 3.5 x faster than building the sub-messages
        t.timestamp.seconds, t.timestamp.nanos = seconds, nanos
        t.parent_frame_id, t.child_frame_id = parent, child
        t.translation.x, t.translation.y, t.translation.z = x, y, z
        t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = qx, qy, qz, qw
    return msg


@dataclass(frozen=True)
class MeshEntity:
    """A triangle mesh placed in a frame, drawn by Foxglove's 3D panel.

    Attributes
    ----------
    id : str
        Entity id; logging the same id again on the topic replaces the entity.
    vertices : (V, 3) float
        Metres, in the entity frame.
    faces : (F, 3) int
        Vertex indices in [0, V), counter-clockwise seen from outside.
    pose : (4, 4) float
        Rigid pose of the entity frame in the ``frame_id`` given to ``log_meshes``.
    rgba : tuple of 4 float
        Colour in [0, 1].
    metadata : Mapping[str, str]
        Key/value pairs shown with the entity (e.g. object name, mesh file).
    """

    id: str
    vertices: np.ndarray
    faces: np.ndarray
    pose: np.ndarray
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    metadata: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"MeshEntity {self.id!r}"
        vertices = check_array(f"{where} vertices", self.vertices, (None, 3), "f", "(V, 3) float vertices in metres")
        faces = check_array(f"{where} faces", self.faces, (None, 3), "iu", "(F, 3) int vertex indices")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise RecordError(
                f"{where} faces: indices must lie in [0, {len(vertices)}), got range [{faces.min()}, {faces.max()}]"
            )
        check_pose(f"{where} pose", self.pose)
        if len(self.rgba) != 4 or not all(0.0 <= float(c) <= 1.0 for c in self.rgba):
            raise RecordError(f"{where} rgba: expected 4 floats in [0, 1], got {self.rgba!r}")
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in self.metadata.items()):
            raise RecordError(f"{where} metadata: expected str keys and str values, got {dict(self.metadata)!r}")


def scene_update(entities: Sequence[MeshEntity], *, frame_id: str, time_ns: int) -> SceneUpdate:
    """One ``foxglove.SceneEntity`` per mesh, each with a single-colour ``TriangleListPrimitive``
    (``points`` = vertices, ``indices`` = ``faces.ravel()``) placed at the entity's pose in ``frame_id``."""
    msg = SceneUpdate()
    for index, entity in enumerate(entities):
        if not isinstance(entity, MeshEntity):
            raise RecordError(f"entities[{index}]: expected a MeshEntity, got {describe(entity)}")
        triangles = TriangleListPrimitive(
            pose=_pose(check_pose(f"MeshEntity {entity.id!r} pose", entity.pose)),
            color=Color(r=entity.rgba[0], g=entity.rgba[1], b=entity.rgba[2], a=entity.rgba[3]),
            indices=np.asarray(entity.faces).ravel().tolist(),
        )
        for x, y, z in np.asarray(entity.vertices, dtype=np.float64).tolist():
            triangles.points.add(x=x, y=y, z=z)
        msg.entities.append(
            SceneEntity(
                timestamp=timestamp(time_ns),
                frame_id=frame_id,
                id=entity.id,
                frame_locked=True,
                metadata=[KeyValuePair(key=k, value=v) for k, v in entity.metadata.items()],
                triangles=[triangles],
            )
        )
    return msg
