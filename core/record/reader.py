"""`RunRecord`: read a run record written by `Recorder`, whole or cut short by a crash.

A complete file (valid footer and summary) is read through its chunk index (`biggrasp.record.indexed`:
chunks decompressed ahead in threads), messages in log-time order as the mcap library's indexed reader
returns them. A truncated file has no footer: its records are streamed from the start and reading
stops cleanly at the end of the last whole record, so every message of every complete chunk comes back,
in file order, and nothing raises.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from biggrasp.errors import RecordError
from biggrasp.record.indexed import ChunkError, first_chunk_error, indexed_messages, stream_messages, supported
from biggrasp.record.wire import raw_image_view

__all__ = ["DamagedRecordError", "RunRecord", "TopicInfo", "RecordMessage", "RecordedImage", "image_to_array"]

MAGIC = b"\x89MCAP0\r\n"
RAW_IMAGE = "foxglove.RawImage"
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary start, summary offset start, summary crc
_RECORD_PREFIX = struct.Struct("<BQ")
_FOOTER = struct.Struct("<BQQQI")

# What a damaged tail can throw while being parsed: short reads (EndOfFile is an McapError), bad CRCs
# (ValueError), half-written fields (struct.error) and cut zstd frames.
_TAIL_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, UnicodeDecodeError)


class DamagedRecordError(RecordError):
    """A complete record (valid footer) whose chunk, index or message cannot be read: the file was damaged
    after it was written. The messages before the damage were returned: `messages` of them; `reason` says what
    could not be read (``"chunk at 57: CRC mismatch ..."``)."""

    def __init__(self, path: Path, messages: int, reason: str) -> None:
        super().__init__(f"{path}: damaged after {messages} messages ({reason})")
        self.messages = messages
        self.reason = reason


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a record: its schema, encoding and how many messages it holds."""

    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


@dataclass(frozen=True)
class RecordMessage:
    """One decoded message.

    Attributes
    ----------
    topic : str
    log_time_ns : int
        Nanoseconds since the Unix epoch.
    schema_name : str
        E.g. ``"foxglove.RawImage"`` or the JSON schema title.
    data : dict or protobuf message
        A dict for JSON channels; for protobuf channels a message built from the schema stored in the
        file (a class of its own, not ``foxglove_schemas_protobuf``'s, so compare fields, not types).
    """

    topic: str
    log_time_ns: int
    schema_name: str
    data: Any


@dataclass(frozen=True)
class RecordedImage:
    """A ``foxglove.RawImage`` read straight into an array (``RunRecord.messages(image_arrays=True)``).

    Attributes
    ----------
    frame_id : str
    encoding : str
        As recorded (``32FC1``, ``mono8``, ``16UC1``, ``rgb8`` ...).
    array : np.ndarray
        As `image_to_array` returns it for the same message.
    """

    frame_id: str
    encoding: str
    array: np.ndarray


def _recorded_image(data: memoryview) -> RecordedImage:
    view = raw_image_view(data)
    return RecordedImage(frame_id=view.frame_id, encoding=view.encoding, array=image_to_array(view))


def _schema_name(schema: Schema | None) -> str:
    return schema.name if schema is not None else ""


class _JsonDecoderFactory(DecoderFactory):
    """Decodes ``json`` channels to dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data if isinstance(data, (bytes, str)) else bytes(data))


def _has_valid_footer(file: IO[bytes], size: int) -> bool:
    """Whether the file ends with a footer record (with a matching summary CRC) and the closing magic."""
    if size < len(MAGIC) + _FOOTER_SIZE + len(MAGIC):
        return False
    footer_start = size - _FOOTER_SIZE - len(MAGIC)
    file.seek(footer_start)
    tail = file.read(_FOOTER_SIZE + len(MAGIC))
    if tail[_FOOTER_SIZE:] != MAGIC:
        return False
    opcode, length, summary_start, _, summary_crc = _FOOTER.unpack(tail[:_FOOTER_SIZE])
    if opcode != Opcode.FOOTER or length != _FOOTER_SIZE - 9 or summary_start >= footer_start:
        return False
    if summary_crc == 0:
        return True
    crc_start = summary_start if summary_start else footer_start
    if crc_start < len(MAGIC):
        return False
    file.seek(crc_start)
    covered = file.read(footer_start - crc_start) + tail[: _FOOTER_SIZE - 4]
    return zlib.crc32(covered) == summary_crc


def _complete_prefix_length(file: IO[bytes], size: int) -> int:
    """Byte length of the magic plus every whole top-level record (stops at a record cut short)."""
    position = len(MAGIC)
    while position + _RECORD_PREFIX.size <= size:
        file.seek(position)
        opcode, length = _RECORD_PREFIX.unpack(file.read(_RECORD_PREFIX.size))
        end = position + _RECORD_PREFIX.size + length
        if opcode == 0 or end > size:  # opcode 0 is reserved: zero-filled tail of a crashed write
            break
        position = end
        if opcode == Opcode.FOOTER:
            break
    return position


class RunRecord:
    """A run record on disk.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file written by `Recorder`, complete or truncated.

    Raises
    ------
    RecordError
        The file is missing, unreadable or not an MCAP file.
    """

    def __init__(self, path: str | Path) -> None:
        self._path = Path(path)
        try:
            with open(self._path, "rb") as file:
                magic = file.read(len(MAGIC))
                size = file.seek(0, io.SEEK_END)
                if magic != MAGIC:
                    raise RecordError(f"{self._path} is not an MCAP file (its first bytes are {magic[:8]!r})")
                complete = _has_valid_footer(file, size)
                self._summary: Summary | None = None
                if complete:
                    try:
                        file.seek(0)
                        self._summary = make_reader(file).get_summary()
                    except _TAIL_ERRORS as err:
                        raise RecordError(f"{self._path}: the MCAP summary cannot be read: {err}") from None
                self._prefix_length = size if complete else _complete_prefix_length(file, size)
        except FileNotFoundError:
            raise RecordError(f"{self._path}: no such run record") from None
        except OSError as err:
            raise RecordError(f"{self._path}: cannot read the run record: {err}") from None
        self._truncated = not complete

    @property
    def path(self) -> Path:
        """The ``.mcap`` file."""
        return self._path

    @property
    def truncated(self) -> bool:
        """True when the file has no valid footer (the run crashed or the file was cut)."""
        return self._truncated

    def first_chunk_damage(self) -> str | None:
        """Why the record's first whole chunk (in file order) cannot be read, or None when it reads or the file
        holds no whole chunk: tells a record damaged in its first chunk from one cut before it."""
        with open(self._path, "rb") as file:
            return first_chunk_error(file, len(MAGIC), self._prefix_length)

    def _decoders(self) -> list[DecoderFactory]:
        return [ProtobufDecoderFactory(), _JsonDecoderFactory()]

    # -- raw iteration ---------------------------------------------------------------------------

    def _raw(
        self, file: IO[bytes], topics: list[str] | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """The raw messages; a message's data is valid only until the next one is asked for (the buffer of a
        chunk is written again once its messages are handed out), so each is decoded before the next."""
        if self._summary is not None and supported(self._summary):
            count = 0
            try:
                for item in indexed_messages(file, self._summary, topics, reuse=True):  # each is decoded before the next
                    yield item
                    count += 1
            except ChunkError as err:
                raise DamagedRecordError(self._path, count, str(err)) from None
            return
        if self._summary is not None:
            count = 0
            try:
                for item in make_reader(file, validate_crcs=True).iter_messages(topics=topics, log_time_order=True):
                    yield item
                    count += 1
            except _TAIL_ERRORS as err:
                raise DamagedRecordError(self._path, count, f"{type(err).__name__}: {err}") from None
            return
        yield from stream_messages(file, len(MAGIC), self._prefix_length, topics, reuse=True)

    # -- public -----------------------------------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        """Every topic with its schema name, message encoding and message count, sorted by topic.

        Counts come from the summary statistics of a complete file and from a scan otherwise.
        """
        counts: dict[str, list[Any]] = {}
        summary = self._summary
        if summary is not None and summary.statistics is not None:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                n = summary.statistics.channel_message_counts.get(channel.id, 0)
                entry = counts.setdefault(channel.topic, [_schema_name(schema), channel.message_encoding, 0])
                entry[2] += n
        else:
            with open(self._path, "rb") as file:
                for schema, channel, _ in self._raw(file, None):
                    entry = counts.setdefault(channel.topic, [_schema_name(schema), channel.message_encoding, 0])
                    entry[2] += 1
        return [TopicInfo(topic, *counts[topic]) for topic in sorted(counts)]

    def messages(self, topics: Iterable[str] | None = None, *, image_arrays: bool = False) -> Iterator[RecordMessage]:
        """Decoded messages, in log-time order for a complete file and file order for a truncated one.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics; default all.
        image_arrays : bool, optional
            ``foxglove.RawImage`` messages come as `RecordedImage` (frame, encoding and the pixels as a NumPy
            array, read from the chunk without protobuf: one copy of the pixels instead of three) instead of
            protobuf messages. Default False.
        """
        wanted = None if topics is None else [topics] if isinstance(topics, str) else list(topics)
        factories = self._decoders()
        decoders: dict[int, Callable[[bytes], Any]] = {}
        with open(self._path, "rb") as file:
            for schema, channel, message in self._raw(file, wanted):
                decode = decoders.get(channel.id)
                if decode is None:
                    if image_arrays and channel.message_encoding == "protobuf" and _schema_name(schema) == RAW_IMAGE:
                        decode = _recorded_image
                    else:
                        found = (factory.decoder_for(channel.message_encoding, schema) for factory in factories)
                        decode = next((d for d in found if d is not None), None)
                    if decode is None:
                        raise RecordError(
                            f"{self._path}: topic {channel.topic!r} has encoding {channel.message_encoding!r}, "
                            "which biggrasp cannot decode"
                        )
                    decoders[channel.id] = decode
                try:
                    data = decode(message.data)
                except (DecodeError, ValueError, McapError) as err:
                    raise RecordError(
                        f"{self._path}: message on {channel.topic!r} at {message.log_time} ns cannot be decoded: {err}"
                    ) from None
                yield RecordMessage(
                    topic=channel.topic,
                    log_time_ns=message.log_time,
                    schema_name=_schema_name(schema),
                    data=data,
                )

    def info(self) -> dict[str, Any]:
        """The ``/run/info`` payload: command, argv, seed, config, versions, hostname, start time."""
        for message in self.messages(["/run/info"]):
            return message.data
        raise RecordError(f"{self._path}: no /run/info message (the record was cut before its first chunk)")

    def end(self) -> dict[str, Any] | None:
        """The ``/run/end`` payload (status, error, duration_s), or None when the run never finished."""
        for message in self.messages(["/run/end"]):
            return message.data
        return None


_IMAGE_LAYOUTS = {  # encoding -> (little-endian dtype, channels)
    "32FC1": ("<f4", 1),
    "16UC1": ("<u2", 1),
    "mono16": ("<u2", 1),
    "mono8": ("u1", 1),
    "8UC1": ("u1", 1),
    "rgb8": ("u1", 3),
}


def image_to_array(msg: Any) -> np.ndarray:
    """A decoded ``foxglove.RawImage`` (a protobuf message or a `biggrasp.record.wire.RawImageView`) as a
    NumPy array.

    Returns
    -------
    np.ndarray
        ``32FC1`` -> (H, W) float32; ``16UC1``/``mono16`` -> (H, W) uint16; ``mono8``/``8UC1`` ->
        (H, W) uint8 (masks are 0 / 255); ``rgb8`` -> (H, W, 3) uint8. A new, writable array.

    Raises
    ------
    RecordError
        Unknown encoding, or a step or data length that does not fit the image size.
    """
    layout = _IMAGE_LAYOUTS.get(msg.encoding)
    if layout is None:
        raise RecordError(f"image encoding {msg.encoding!r} is not supported (known: {', '.join(_IMAGE_LAYOUTS)})")
    dtype, channels = np.dtype(layout[0]), layout[1]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = msg.data  # a protobuf bytes field: fetched once
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes or len(data) < step * height:
        raise RecordError(
            f"{msg.encoding} image of {width}x{height}: step {step} and {len(data)} data bytes do not fit "
            f"(need step >= {row_bytes} and step * height bytes)"
        )
    if step == row_bytes:  # tightly packed rows (as biggrasp writes them): one copy
        pixels = np.frombuffer(data, dtype=dtype, count=height * width * channels).astype(dtype.newbyteorder("="))
    else:
        rows = np.frombuffer(data, dtype=np.uint8, count=step * height).reshape(height, step)[:, :row_bytes]
        pixels = np.ascontiguousarray(rows).view(dtype).astype(dtype.newbyteorder("="))
    return pixels.reshape((height, width, channels) if channels > 1 else (height, width))
