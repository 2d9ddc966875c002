"""Foxglove messages read from their protobuf wire bytes where protobuf's object per field is the cost:
``foxglove.RawImage`` without building a message, and the points of a ``foxglove.TriangleListPrimitive``
as one array.

Parsing a RawImage with protobuf copies its pixel bytes twice (into the message, then out of it as a
``bytes`` object) before NumPy copies them a third time. `raw_image_view` walks the message's top-level
fields instead and hands out the pixels as a ``memoryview`` of the bytes it was given (for a record, its
decompressed chunk): `biggrasp.record.image_to_array` then makes the one copy the array needs. Field numbers
come from the schema class of ``foxglove_schemas_protobuf``, the schema every record stores.

The vertices of a mesh are a repeated ``foxglove.Point3`` message field: protobuf hands them out one Python
object per point (about 0.4 us each). `triangle_points` finds the points in the serialized primitive with
one loop over their two-byte heads and reads every coordinate with NumPy at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

__all__ = ["RawImageView", "WireError", "raw_image_view", "triangle_points"]

_NUMBER = {f.name: f.number for f in RawImage.DESCRIPTOR.fields}
_POINTS = TriangleListPrimitive.DESCRIPTOR.fields_by_name["points"].number
_COORDINATE = {f.number: ("x", "y", "z").index(f.name) for f in Point3.DESCRIPTOR.fields}  # field number -> column
_VARINT, _FIXED64, _LENGTH, _FIXED32 = 0, 1, 2, 5


class WireError(ValueError):
    """Bytes that are not a well-formed protobuf message (cut short, bad tag or wire type)."""


@dataclass(frozen=True)
class RawImageView:
    """The fields of a ``foxglove.RawImage`` that an image is made from; the pixels are not copied.

    Attributes
    ----------
    frame_id : str
    width, height : int
        Pixels.
    encoding : str
        E.g. ``32FC1``, ``mono8``, ``16UC1``, ``rgb8``.
    step : int
        Bytes per row.
    data : memoryview
        The pixel bytes, a view into the buffer the message was read from (which it keeps alive).
    """

    frame_id: str
    width: int
    height: int
    encoding: str
    step: int
    data: memoryview


def _varint(buffer: memoryview, at: int, end: int) -> tuple[int, int]:
    """(value, position after it) of the base-128 varint at `at`."""
    value = shift = 0
    while at < end:
        byte = buffer[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, at
        shift += 7
        if shift > 63:
            raise WireError("a varint longer than 10 bytes")
    raise WireError("the message ends inside a varint")


def _fields(buffer: memoryview) -> dict[int, int | memoryview]:
    """Field number -> value of every top-level field (the last one of a number, as protobuf keeps for
    singular fields): varints and fixed-width integers as int, length-delimited fields as views."""
    fields: dict[int, int | memoryview] = {}
    at, end = 0, len(buffer)
    while at < end:
        tag = buffer[at]
        if tag < 0x80:  # every tag of a message with field numbers below 16: one byte
            at += 1
        else:
            tag, at = _varint(buffer, at, end)
        number, wire_type = tag >> 3, tag & 7
        if number == 0:
            raise WireError("field number 0")
        if wire_type == _LENGTH:
            length, at = _varint(buffer, at, end)
            if at + length > end:
                raise WireError(f"field {number}: {length} bytes run past the message's end")
            fields[number] = buffer[at : at + length]
            at += length
        elif wire_type == _FIXED32 or wire_type == _FIXED64:
            size = 4 if wire_type == _FIXED32 else 8
            if at + size > end:
                raise WireError(f"field {number}: the message ends inside it")
            fields[number] = int.from_bytes(buffer[at : at + size], "little")
            at += size
        elif wire_type == _VARINT:
            fields[number], at = _varint(buffer, at, end)
        else:
            raise WireError(f"field {number}: wire type {wire_type} (groups) is not read here")
    return fields


_EMPTY = memoryview(b"")
_INTEGERS = tuple((name, _NUMBER[name]) for name in ("width", "height", "step"))
_VIEWS = tuple((name, _NUMBER[name]) for name in ("frame_id", "encoding", "data"))


def raw_image_view(data: bytes | memoryview) -> RawImageView:
    """The `RawImageView` of the serialized ``foxglove.RawImage`` `data`; fields it lacks have protobuf's
    defaults (0, empty).

    Raises
    ------
    WireError
        `data` is not a well-formed message, or a field has another wire type than RawImage gives it.
    UnicodeDecodeError
        ``frame_id`` or ``encoding`` is not UTF-8.
    """
    fields = _fields(memoryview(data).cast("B") if isinstance(data, memoryview) and data.format != "B" else memoryview(data))
    values: dict[str, Any] = {}
    for name, number in _INTEGERS:
        value = values[name] = fields.get(number, 0)
        if not isinstance(value, int):
            raise WireError(f"RawImage.{name}: expected an integer field, got a length-delimited one")
    for name, number in _VIEWS:
        value = values[name] = fields.get(number, _EMPTY)
        if isinstance(value, int):
            raise WireError(f"RawImage.{name}: expected a length-delimited field, got an integer one")
    return RawImageView(frame_id=str(values["frame_id"], "utf-8"), width=values["width"], height=values["height"],
                        encoding=str(values["encoding"], "utf-8"), step=values["step"], data=values["data"])


def _point_heads(wire: bytes) -> list[int]:
    """The offset of the head (tag byte) of every points entry of a serialized TriangleListPrimitive.

    The points are stepped over by their one-byte lengths (the loop that costs, kept to two lines); the
    caller checks those lengths, since a longer one would have been misread."""
    starts: list[int] = []
    append = starts.append
    head = (_POINTS << 3) | _LENGTH
    buffer = memoryview(wire)
    at, end = 0, len(wire)
    try:
        while at < end:
            if wire[at] == head:
                append(at)
                at += 2 + wire[at + 1]
                continue
            tag, at = _varint(buffer, at, end)  # another field: skipped
            wire_type = tag & 7
            if wire_type == _LENGTH:
                length, at = _varint(buffer, at, end)
                at += length
            elif wire_type == _VARINT:
                _, at = _varint(buffer, at, end)
            elif wire_type in (_FIXED32, _FIXED64):
                at += 4 if wire_type == _FIXED32 else 8
            else:
                raise WireError(f"field {tag >> 3}: wire type {wire_type} (groups) is not read here")
    except IndexError:
        raise WireError("the message ends inside a field") from None
    if at != end:
        raise WireError("the message ends inside a field")
    return starts


def triangle_points(primitives: Sequence[TriangleListPrimitive]) -> list[np.ndarray]:
    """The ``points`` of each primitive as an (N, 3) float64 array of x, y, z (metres, in the primitive's frame).

    Read from the primitives' wire bytes, all at once, when every point is a plain Point3 (its coordinates
    as doubles, in field order, each at most once: what protobuf writes; a coordinate of 0 is left out);
    otherwise from the protobuf objects. The same numbers either way.
    """
    wires = [primitive.SerializeToString() for primitive in primitives]
    heads: list[int] = []
    counts: list[int] = []
    offset = 0
    try:
        for wire in wires:
            found = _point_heads(wire)
            heads.extend([offset + h for h in found] if offset else found)
            counts.append(len(found))
            offset += len(wire)
    except WireError:
        found = None
    points = _read_points(b"".join(wires), heads) if found is not None else None
    if points is None:
        return [_protobuf_points(primitive) for primitive in primitives]
    return np.split(points, np.cumsum(counts)[:-1]) if counts else []


def _protobuf_points(primitive: TriangleListPrimitive) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in primitive.points], dtype=np.float64).reshape(-1, 3)


_FIELD = 9  # one coordinate: a one-byte tag and 8 bytes of double
_COLUMN_OF_TAG = np.full(256, -1, dtype=np.int64)  # tag byte -> column of points (-1: not a coordinate)
_COLUMN_OF_TAG[[(number << 3) | _FIXED64 for number in _COORDINATE]] = list(_COORDINATE.values())
_COLUMN_OF_TAG.flags.writeable = False


def _read_points(wire: bytes, heads: list[int]) -> np.ndarray | None:
    """The (N, 3) points of the entries whose heads are at `heads`, or None when an entry has a length of
    more than one byte or holds anything but up to three distinct coordinates in field order."""
    count = len(heads)
    points = np.zeros((count, 3), dtype=np.float64)
    if count == 0:
        return points
    data = np.frombuffer(wire, dtype=np.uint8)
    start = np.asarray(heads, dtype=np.int64) + 2
    length = data[start - 1].astype(np.int64)
    if (length % _FIELD).any() or (length > 3 * _FIELD).any():  # also every length of 0x80 and more
        return None
    if len(data) < 8:
        return None
    eight = np.lib.stride_tricks.as_strided(data, shape=(len(data) - 7, 8), strides=(1, 1), writeable=False)  # row q: bytes q..q+7
    previous = np.full(count, -1, dtype=np.int64)
    for k in range(3):
        has = np.flatnonzero(length > k * _FIELD)
        if has.size == 0:
            break
        at = start[has] + k * _FIELD
        column = _COLUMN_OF_TAG[data[at]]
        if (column < 0).any() or (column <= previous[has]).any():
            return None
        previous[has] = column
        points[has, column] = eight[at + 1].view("<f8")[:, 0]
    return points
