"""Messages of an MCAP record with chunks decompressed ahead in threads: a complete record in log-time order
through its chunk index (`indexed_messages`), a record cut short in file order (`stream_messages`).

The mcap library's indexed reader puts every chunk and every message through a Python-level priority queue
and decompresses one chunk at a time. Here chunks are taken in the index's order (message start time, then
file offset), read with ``os.pread`` and decompressed (zstd releases the GIL) and CRC-checked (ISA-L's
crc32, about six times zlib's) by a small thread pool a few chunks ahead of the caller, and messages are merged with a heap of plain tuples, emitted
once no later chunk can hold an earlier message. The order is the mcap reader's: log time, then chunk
offset, then position in the chunk. A record cut short (no footer, so no index) is walked record by record
up to a given length, its chunks decompressed ahead the same way, and its messages come in file order.

Chunks are decompressed into buffers of a pool (`_Buffers`). With ``reuse=True`` a chunk's buffer goes back
to the pool once its last message has been handed out and the next one is asked for, so a long read keeps
writing into the same few megabytes: freeing a megabyte per chunk and allocating the next made the C
library give the memory back to the system and fault it in again page by page, which cost about a quarter
of the CPU time of a read (measured on a 325 MB record: 0.3 to 0.65 s of system time in 2 to 2.5 s).
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import threading
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import IO, Any

import zstandard
from mcap.opcode import Opcode
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary

try:  # ISA-L's CRC-32 is ~6x zlib's, a fifth of a replay's CPU time; zlib's gives the same value where isal is missing
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; this keeps records readable without it
    from zlib import crc32

__all__ = ["ChunkError", "READ_AHEAD", "first_chunk_error", "indexed_messages", "stream_messages", "supported"]

READ_AHEAD = 4
"""Chunks decompressed ahead of the one being read (memory: about this many uncompressed chunks)."""
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, message start, message end, uncompressed size, crc
_RECORD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


class ChunkError(ValueError):
    """A chunk that does not parse, decompress or match its CRC."""


def supported(summary: Summary) -> bool:
    """Whether every chunk is zstd-compressed or stored (the compressions read here)."""
    return all(c.compression in ("zstd", "") for c in summary.chunk_indexes)


class _Buffers:
    """Decompression buffers of one read, taken by the worker threads and given back by the reader."""

    def __init__(self) -> None:
        self._free: list[bytearray] = []
        self._lock = threading.Lock()
        self._local = threading.local()  # a zstd decompressor per thread (one is not safe to share)

    def take(self, size: int) -> bytearray:
        """A buffer of at least `size` bytes: a free one if one is large enough, else a new one."""
        with self._lock:
            for k, buffer in enumerate(self._free):
                if len(buffer) >= size:
                    return self._free.pop(k)
        return bytearray(size)

    def give(self, buffer: bytearray) -> None:
        """`buffer` may be written again (nothing refers to what it holds)."""
        with self._lock:
            self._free.append(buffer)

    def decompressor(self) -> zstandard.ZstdDecompressor:
        found = getattr(self._local, "zstd", None)
        if found is None:
            found = self._local.zstd = zstandard.ZstdDecompressor()
        return found


def _read_chunk(fd: int, offset: int, chunk_length: int, validate_crc: bool, buffers: _Buffers) -> tuple[bytearray, memoryview]:
    """(buffer, records): the uncompressed records of the chunk record of `chunk_length` bytes (opcode and
    length included) at `offset`, as a view of the start of a buffer taken from `buffers`."""
    raw = os.pread(fd, chunk_length, offset)
    if len(raw) != chunk_length or len(raw) < _CHUNK_HEAD.size:
        raise ChunkError(f"chunk at {offset}: {len(raw)} of {chunk_length} bytes")
    opcode, length, _, _, size, crc = _CHUNK_HEAD.unpack_from(raw, 0)
    if opcode != Opcode.CHUNK or length + 9 != chunk_length:
        raise ChunkError(f"no chunk record at {offset} (opcode {opcode:#x}, length {length})")
    at = _CHUNK_HEAD.size
    (name_length,) = _U32.unpack_from(raw, at)
    try:
        compression = raw[at + 4 : at + 4 + name_length].decode("utf-8")
    except UnicodeDecodeError:
        raise ChunkError(f"chunk at {offset}: its compression name is not UTF-8 text") from None
    at += 4 + name_length
    (records_length,) = _U64.unpack_from(raw, at)
    records = memoryview(raw)[at + 8 : at + 8 + records_length]
    if len(records) != records_length:
        raise ChunkError(f"chunk at {offset}: its records run past its end")
    if compression not in ("zstd", ""):
        raise ChunkError(f"chunk at {offset}: compression {compression!r} is not read here")
    # The header's size is checked before a buffer of that size is taken: a damaged size field would otherwise
    # ask for terabytes (MemoryError) or more than an index holds (OverflowError).
    if compression == "" and records_length != size:
        raise ChunkError(f"chunk at {offset}: {records_length} bytes stored, its header says {size}")
    if compression == "zstd":
        try:
            framed = zstandard.frame_content_size(records)
        except zstandard.ZstdError as err:
            raise ChunkError(f"chunk at {offset}: not a zstd frame ({err})") from None
        if framed >= 0 and framed != size:
            raise ChunkError(f"chunk at {offset}: its zstd frame holds {framed} bytes uncompressed, its header says {size}")
    buffer = buffers.take(size)
    data = memoryview(buffer)[:size]
    if compression == "zstd":
        reader = buffers.decompressor().stream_reader(records, read_size=max(1, records_length))
        got = 0
        try:
            while got < size:
                n = reader.readinto(data[got:])
                if n == 0:
                    break
                got += n
            more = reader.read(1) if got == size else b""
        except zstandard.ZstdError as err:
            buffers.give(buffer)
            raise ChunkError(f"chunk at {offset}: {err}") from None
        if got != size or more:
            raise ChunkError(f"chunk at {offset}: {'more than' if got == size else got} bytes uncompressed, its header says {size}")
    else:
        data[:] = records
    if validate_crc and crc != 0 and crc32(data) != crc:
        buffers.give(buffer)
        raise ChunkError(f"chunk at {offset}: CRC mismatch (the chunk was changed after it was written)")
    return buffer, data


def _messages_of(data: bytes, wanted: set[int] | None) -> Iterator[tuple[int, int, int, int, int, memoryview]]:
    """(log time, position in the chunk, channel id, sequence, publish time, data) of every message record
    (of the `wanted` channel ids, default all); data is a view into the chunk, not a copy."""
    view = memoryview(data)
    at, end, position = 0, len(data), 0
    while at < end:
        opcode, length = _RECORD.unpack_from(data, at)
        body = at + _RECORD.size
        if body + length > end:
            raise ChunkError(f"a record of {length} bytes runs past its chunk's end")
        if opcode == Opcode.MESSAGE:
            channel, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body)
            if wanted is None or channel in wanted:
                yield log_time, position, channel, sequence, publish_time, view[body + _MESSAGE_HEAD.size : body + length]
        at = body + length
        position += 1


def indexed_messages(file: IO[bytes], summary: Summary, topics: list[str] | None, *, validate_crc: bool = True,
                     workers: int | None = None, reuse: bool = False) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every message (of `topics`, default all) of a complete record in log-time order.

    A message's ``data`` is a ``memoryview`` into its uncompressed chunk (protobuf parses it as it is;
    ``bytes(data)`` makes a copy). Without `reuse` it keeps that chunk in memory while it is referenced;
    with `reuse` it is valid only until the next message is asked for (the chunk's buffer is then written
    again), for a caller that decodes each message before it takes the next.

    Raises
    ------
    ChunkError
        A chunk is damaged; the messages that come before it in log time have been yielded.
    """
    channels = summary.channels
    wanted = None if topics is None else {cid for cid, c in channels.items() if c.topic in topics}
    order = sorted((c for c in summary.chunk_indexes if wanted is None or wanted & set(c.message_index_offsets)),
                   key=lambda c: (c.message_start_time, c.chunk_start_offset))
    if not order:
        return
    fd = file.fileno()
    workers = workers if workers is not None else min(4, os.cpu_count() or 1)
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 and len(order) > 1 else None
    buffers = _Buffers()
    pending: list[Future] = []
    heap: list[tuple] = []
    held: dict[int, list] = {}  # chunk number -> [its buffer, its messages still in the heap]

    def read(k: int) -> tuple[bytearray, memoryview]:
        return _read_chunk(fd, order[k].chunk_start_offset, order[k].chunk_length, validate_crc, buffers)

    def submit(k: int) -> None:
        if pool is not None and k < len(order):
            pending.append(pool.submit(read, k))

    def emit(item: tuple) -> tuple[Schema | None, Channel, Message]:
        log_time, _, _, chunk, channel_id, sequence, publish_time, data = item
        channel = channels[channel_id]
        schema = summary.schemas.get(channel.schema_id) if channel.schema_id else None
        return schema, channel, Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time, data=data)

    def release(chunk: int) -> None:  # one message of `chunk` was handed out and the next one asked for
        entry = held[chunk]
        entry[1] -= 1
        if entry[1] == 0:
            del held[chunk]
            if reuse:
                buffers.give(entry[0])

    try:
        for k in range(min(READ_AHEAD, len(order))):
            submit(k)
        for k, index in enumerate(order):
            try:
                buffer, data = pending.pop(0).result() if pool is not None else read(k)
                submit(k + READ_AHEAD)
                count = 0
                for log_time, position, channel_id, sequence, publish_time, payload in _messages_of(data, wanted):
                    heapq.heappush(heap, (log_time, index.chunk_start_offset, position, k, channel_id, sequence, publish_time, payload))
                    count += 1
                if count:
                    held[k] = [buffer, count]
                elif reuse:
                    buffers.give(buffer)
            except (ChunkError, zstandard.ZstdError, struct.error, UnicodeDecodeError) as err:
                while heap:  # what came before the damage, then the damage
                    item = heapq.heappop(heap)
                    yield emit(item)
                    release(item[3])
                raise ChunkError(str(err)) from None
            following = order[k + 1].message_start_time if k + 1 < len(order) else None
            while heap and (following is None or heap[0][0] < following):
                item = heapq.heappop(heap)
                yield emit(item)
                release(item[3])
    finally:
        if pool is not None:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=True)


def _top_level(fd: int, start: int, end: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, offset, length with its 9-byte head) of every whole top-level record in [start, end)."""
    at = start
    while at + _RECORD.size <= end:
        opcode, length = _RECORD.unpack(os.pread(fd, _RECORD.size, at))
        if at + _RECORD.size + length > end:
            return
        yield opcode, at, _RECORD.size + length
        at += _RECORD.size + length


def stream_messages(file: IO[bytes], start: int, end: int, topics: list[str] | None, *, validate_crc: bool = True,
                    workers: int | None = None, reuse: bool = False) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every message (of `topics`, default all) of the whole records between byte `start` (after the magic)
    and `end`, in file order; stops quietly at the first record or chunk that does not parse (the end of a
    record cut short). Data as `indexed_messages` gives it (`reuse` as there)."""
    fd = file.fileno()
    buffers = _Buffers()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    workers = workers if workers is not None else min(4, os.cpu_count() or 1)
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
    queue: list[tuple[int, Any]] = []  # (opcode, future or raw record) in file order
    walk = _top_level(fd, start, end)

    def fill() -> None:
        chunks = sum(1 for opcode, _ in queue if opcode == Opcode.CHUNK)
        while chunks < READ_AHEAD:
            found = next(walk, None)
            if found is None:
                return
            opcode, offset, length = found
            if opcode == Opcode.CHUNK:
                queue.append((opcode, pool.submit(_read_chunk, fd, offset, length, validate_crc, buffers) if pool is not None else (offset, length)))
                chunks += 1
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                queue.append((opcode, os.pread(fd, length, offset)))

    def records(data: bytes) -> Iterator[tuple[Schema | None, Channel, Message]]:
        for opcode, body in _records_of(data):
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(ReadDataStream(io.BytesIO(body)))
                schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(ReadDataStream(io.BytesIO(body)))
                channels[channel.id] = channel
            elif opcode == Opcode.MESSAGE:
                channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
                channel = channels.get(channel_id)
                if channel is not None and (topics is None or channel.topic in topics):
                    yield (schemas.get(channel.schema_id), channel,
                           Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time, data=body[_MESSAGE_HEAD.size :]))

    try:
        fill()
        while queue:
            opcode, item = queue.pop(0)
            try:
                buffer = None
                if opcode == Opcode.CHUNK:
                    buffer, data = item.result() if pool is not None else _read_chunk(fd, *item, validate_crc, buffers)
                else:
                    data = item
                fill()
                yield from records(data)
                if buffer is not None and reuse:  # its last message was handed out and the next one asked for
                    buffers.give(buffer)
            except (ChunkError, zstandard.ZstdError, struct.error, UnicodeDecodeError, McapError, ValueError):
                return
    finally:
        if pool is not None:
            for _, item in queue:
                if isinstance(item, Future):
                    item.cancel()
            pool.shutdown(wait=True)


def first_chunk_error(file: IO[bytes], start: int, end: int) -> str | None:
    """Why the first whole chunk between byte `start` and `end` cannot be read (``"chunk at <offset>: ..."``), or
    None when it reads or there is none: `stream_messages` stops quietly there, and a record it yields nothing
    from was either cut before its first chunk or damaged in it."""
    fd = file.fileno()
    for opcode, offset, length in _top_level(fd, start, end):
        if opcode != Opcode.CHUNK:
            continue
        try:
            _, data = _read_chunk(fd, offset, length, True, _Buffers())
            for _ in _records_of(data):
                pass
        except (ChunkError, zstandard.ZstdError, struct.error, UnicodeDecodeError) as err:
            text = str(err) if isinstance(err, ChunkError) else f"{type(err).__name__}: {err}"
            return text if text.startswith(("chunk at", "no chunk record")) else f"chunk at {offset}: {text}"
        return None
    return None


def _records_of(data: bytes) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of every record in `data` (a chunk's records, or one top-level record)."""
    view = memoryview(data)
    at, end = 0, len(data)
    while at < end:
        opcode, length = _RECORD.unpack_from(data, at)
        body = at + _RECORD.size
        if body + length > end:
            raise ChunkError(f"a record of {length} bytes runs past its end")
        yield opcode, view[body : body + length]
        at = body + length
