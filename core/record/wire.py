"""``foxglove.RawImage`` read from its protobuf wire bytes without building a protobuf message.

Parsing a RawImage with protobuf copies its pixel bytes twice (into the message, then out of it as a
``bytes`` object) before NumPy copies them a third time. `raw_image_view` walks the message's top-level
fields instead and hands out the pixels as a ``memoryview`` of the bytes it was given (for a record, its
decompressed chunk): `biggrasp.record.image_to_array` then makes the one copy the array needs. Field numbers
come from the schema class of ``foxglove_schemas_protobuf``, the schema every record stores.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

__all__ = ["RawImageView", "WireError", "raw_image_view"]

_NUMBER = {f.name: f.number for f in RawImage.DESCRIPTOR.fields}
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
