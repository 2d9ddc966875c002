"""`Recorder`: one MCAP file per run, zstd-compressed chunks, readable in Foxglove.

Layout of a record (DESIGN.md section 10):

``/run/info`` (JSON, first message)
    command, argv, seed, the resolved config, package versions, hostname, start time.
``/run/end`` (JSON, last message)
    status ``"ok"`` or ``"error"``, the error text, the run's duration.
``/events`` (JSON)
    free-form ``{"message": ..., **fields}`` lines.
images, calibrations, transforms, meshes
    Foxglove well-known protobuf schemas (``foxglove.RawImage`` ...).

The file is written in place (no temporary name): chunks are pushed to disk as soon as they are full,
so a run that crashes leaves a truncated file that `RunRecord` still reads up to its last whole chunk.
"""

from __future__ import annotations

import json
import platform
import socket
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_protobuf.schema import register_schema

from biggrasp import __version__
from biggrasp.errors import RecordError
from biggrasp.record import foxglove
from biggrasp.record.foxglove import MeshEntity

__all__ = ["Recorder", "MeshEntity", "package_versions", "RECORD_FORMAT_VERSION"]

RECORD_FORMAT_VERSION = 1
"""Written into ``/run/info``; bump when topics or payloads change incompatibly."""

VERSIONED_DISTRIBUTIONS = (
    "numpy",
    "warp-lang",
    "trimesh",
    "torch",
    "pydantic",
    "mcap",
    "mcap-protobuf-support",
    "foxglove-schemas-protobuf",
    "protobuf",
    "zstandard",
    "isal",
    "pluggy",
    "zarr",
    "sapien",
    "pin",  # pinocchio's distribution name on PyPI
)

DEFAULT_CHUNK_SIZE = 1 << 20
"""Uncompressed bytes per chunk (1 MiB, the mcap library's default): a crash loses at most the chunk
being filled; smaller chunks lose less but compress worse."""


def package_versions() -> dict[str, str | None]:
    """Versions of Python, biggrasp and the distributions a run depends on (``None`` when not installed).

    biggrasp reports the ``__version__`` of the code actually imported, which may be a source checkout
    that was never installed.
    """
    versions: dict[str, str | None] = {"python": platform.python_version(), "biggrasp": __version__}
    for name in VERSIONED_DISTRIBUTIONS:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return versions


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _check_time(time_ns: int | None) -> int:
    if time_ns is None:
        return time.time_ns()
    if isinstance(time_ns, bool) or not isinstance(time_ns, (int, np.integer)) or time_ns < 0:
        raise RecordError(f"time_ns: expected a non-negative int of nanoseconds since the epoch, got {time_ns!r}")
    return int(time_ns)


class Recorder:
    """Context manager writing one run record.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file to write; parent folders are created and an existing file is replaced.
    command : str
        The biggrasp command being run (``"render"``, ``"pick"`` ...).
    config : Mapping[str, Any]
        The full resolved configuration as plain JSON data (NumPy values and Paths are converted).
    seed : int or None
        The run's random seed.
    argv : sequence of str, optional
        The command line; ``None`` records ``sys.argv``.
    chunk_size : int, optional
        Uncompressed bytes per zstd chunk (default 1 MiB).

    Examples
    --------
    >>> with Recorder(out / "run.mcap", command="render", config=cfg, seed=0) as rec:  # doctest: +SKIP
    ...     rec.log_depth("/camera/depth", depth, frame_id="camera")

    Notes
    -----
    Messages get ``log_time = publish_time = time_ns`` (default: `time.time_ns`). Each topic keeps the
    schema it was first logged with; logging another schema on it raises `RecordError`.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        command: str,
        config: Mapping[str, Any],
        seed: int | None,
        argv: Sequence[str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
    ) -> None:
        if not isinstance(config, Mapping):
            raise RecordError(f"config: expected a mapping of the resolved configuration, got {type(config).__name__}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size <= 0:
            raise RecordError(f"chunk_size: expected a positive int of bytes, got {chunk_size!r}")
        self._path = Path(path)
        self._closed = False
        self._channels: dict[str, tuple[int, str, str]] = {}  # topic -> (channel id, schema name, encoding)
        self._schemas: dict[tuple[str, str], int] = {}  # (schema name, encoding) -> schema id
        self._sequence: dict[int, int] = {}
        self._last_ns = 0
        self._start_monotonic = time.monotonic()
        if self._path.is_dir():
            raise RecordError(f"{self._path}: cannot create the run record: it is a folder")
        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(self._path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as err:
            raise RecordError(f"{self._path}: cannot create the run record ({err.strerror or err})") from None
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library=f"biggrasp/{__version__} {LIBRARY_IDENTIFIER}")
            start_ns = time.time_ns()
            self.log_json(
                "/run/info",
                {
                    "format_version": RECORD_FORMAT_VERSION,
                    "command": command,
                    "argv": list(sys.argv if argv is None else argv),
                    "seed": seed,
                    "config": config,
                    "versions": package_versions(),
                    "hostname": socket.gethostname(),
                    "start_time": datetime.fromtimestamp(start_ns / 1e9, tz=timezone.utc).isoformat(),
                },
                time_ns=start_ns,
                schema_name="biggrasp.RunInfo",
            )
            self.flush()  # the run info reaches the disk even if the process dies before the first chunk fills
        except BaseException as err:
            self._closed = True
            self._discard()
            if isinstance(err, OSError):  # e.g. no space left on the device
                raise RecordError(f"{self._path}: cannot write the run record ({err.strerror or err})") from None
            raise

    def _discard(self) -> None:
        """Close the file of a record that could not be started and remove it, so no empty record is left."""
        try:
            self._file.close()
        except OSError:
            pass  # its buffer could not be written either
        try:
            if self._path.is_file():  # never a device such as /dev/full
                self._path.unlink()
        except OSError:
            pass

    @property
    def path(self) -> Path:
        """The ``.mcap`` file being written."""
        return self._path

    @property
    def closed(self) -> bool:
        """Whether `close` has run."""
        return self._closed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc is None:
            self.close()
        else:
            text = "".join(traceback.format_exception(exc_type, exc, tb))
            self.close("error", f"{type(exc).__name__}: {exc}", traceback_text=text)

    def close(self, status: str = "ok", error: str | None = None, *, traceback_text: str | None = None) -> None:
        """Write ``/run/end`` and finish the file (summary, index, footer). Later calls do nothing.

        Parameters
        ----------
        status : {"ok", "error"}
        error : str, optional
            What went wrong, one line.
        traceback_text : str, optional
            The formatted traceback, stored next to the error.
        """
        if self._closed:
            return
        if status not in ("ok", "error"):
            raise RecordError(f"status: expected 'ok' or 'error', got {status!r}")
        try:
            self.log_json(
                "/run/end",
                {
                    "status": status,
                    "error": error,
                    "traceback": traceback_text,
                    "duration_s": time.monotonic() - self._start_monotonic,
                },
                schema_name="biggrasp.RunEnd",
            )
            self._writer.finish()
        finally:
            self._closed = True
            self._file.close()

    def flush(self) -> None:
        """End the chunk being filled and push everything written so far to the operating system.

        Commands call it after each finished unit of work (a dataset shard, a demo scene), so a run killed
        later still leaves those units readable in its record.
        """
        self._check_open("flush")
        self._writer.flush()

    # -- channels -------------------------------------------------------------------------------------

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise RecordError(f"{self._path}: the record is closed, cannot {what}")

    def _channel(self, topic: str, schema_name: str, encoding: str, schema_data: Any) -> int:
        """Channel id for ``topic``, registering schema and channel on first use.

        ``schema_data`` is the protobuf message class for ``encoding="protobuf"``, else the JSON schema.
        """
        if not isinstance(topic, str) or not topic:
            raise RecordError(f"topic: expected a non-empty str, got {topic!r}")
        known = self._channels.get(topic)
        if known is not None:
            channel_id, known_schema, known_encoding = known
            if (known_schema, known_encoding) != (schema_name, encoding):
                raise RecordError(
                    f"{self._path}: topic {topic!r} carries {known_schema} ({known_encoding}) messages, "
                    f"cannot log {schema_name} ({encoding}) on it"
                )
            return channel_id
        schema_id = self._schemas.get((schema_name, encoding))
        if schema_id is None:
            if encoding == "protobuf":
                schema_id = register_schema(self._writer, schema_data)
            else:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(schema_data).encode()
                )
            self._schemas[(schema_name, encoding)] = schema_id
        message_encoding = "protobuf" if encoding == "protobuf" else "json"
        channel_id = self._writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=schema_id)
        self._channels[topic] = (channel_id, schema_name, encoding)
        return channel_id

    @property
    def last_time_ns(self) -> int:
        """The latest log time of any message written so far (0 before the first): a command that stamps its
        messages on a timeline of its own (a pick run's simulated time) starts the next one after it, so that
        log-time order stays the order things happened in."""
        return self._last_ns

    def _write(self, channel_id: int, payload: bytes, time_ns: int) -> None:
        self._last_ns = max(self._last_ns, time_ns)
        sequence = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = sequence + 1
        self._writer.add_message(channel_id, log_time=time_ns, data=payload, publish_time=time_ns, sequence=sequence)
        # a chunk the writer just completed goes to the OS now, not when the 8 KiB file buffer fills
        self._file.flush()

    def _log_protobuf(self, topic: str, message: Any, time_ns: int) -> None:
        name = message.DESCRIPTOR.full_name
        self._write(self._channel(topic, name, "protobuf", type(message)), message.SerializeToString(), time_ns)

    # -- JSON -----------------------------------------------------------------------------------------

    def log_json(
        self, topic: str, data: Mapping[str, Any], *, time_ns: int | None = None, schema_name: str | None = None
    ) -> None:
        """Log a JSON object on a JSON-schema channel.

        Parameters
        ----------
        topic : str
        data : Mapping[str, Any]
            JSON data; NumPy scalars and arrays (``tolist``), tuples and Paths are converted.
            NaN and infinity are refused because JSON (and Foxglove) cannot read them.
        time_ns : int, optional
            Log time in nanoseconds since the Unix epoch; default now.
        schema_name : str, optional
            Title of the channel's permissive ``{"type": "object"}`` JSON schema; default: the name the
            topic already has, else the topic.
        """
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        if not isinstance(data, Mapping):
            raise RecordError(f"{topic}: expected a mapping of JSON data, got {type(data).__name__}")
        if schema_name is None:
            known = self._channels.get(topic) if isinstance(topic, str) else None
            schema_name = known[1] if known is not None and known[2] == "jsonschema" else topic
        try:
            payload = json.dumps(dict(data), default=_json_default, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError) as err:
            raise RecordError(f"{topic}: data cannot be written as JSON: {err}") from None
        channel_id = self._channel(topic, schema_name, "jsonschema", {"type": "object", "title": schema_name})
        self._write(channel_id, payload.encode(), stamp)

    def log_event(self, message: str, **fields: Any) -> None:
        """Log ``{"message": message, **fields}`` on ``/events``, timed now."""
        self.log_json("/events", {"message": message, **fields}, schema_name="biggrasp.Event")

    # -- images ---------------------------------------------------------------------------------------

    def log_depth(self, topic: str, depth: np.ndarray, *, frame_id: str, time_ns: int | None = None) -> None:
        """``depth`` : (H, W) float32, metres along the optical axis -> ``foxglove.RawImage`` ``32FC1``."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.depth_image(depth, frame_id=frame_id, time_ns=stamp), stamp)

    def log_mask(self, topic: str, mask: np.ndarray, *, frame_id: str, time_ns: int | None = None) -> None:
        """``mask`` : (H, W) bool -> ``foxglove.RawImage`` ``mono8`` (0 / 255)."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.mask_image(mask, frame_id=frame_id, time_ns=stamp), stamp)

    def log_ids(self, topic: str, ids: np.ndarray, *, frame_id: str, time_ns: int | None = None) -> None:
        """``ids`` : (H, W) int in [0, 65535] -> ``foxglove.RawImage`` ``16UC1``; out of range raises."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.ids_image(ids, frame_id=frame_id, time_ns=stamp), stamp)

    def log_rgb(self, topic: str, rgb: np.ndarray, *, frame_id: str, time_ns: int | None = None) -> None:
        """``rgb`` : (H, W, 3) uint8 -> ``foxglove.RawImage`` ``rgb8``."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.rgb_image(rgb, frame_id=frame_id, time_ns=stamp), stamp)

    # -- geometry -------------------------------------------------------------------------------------

    def log_camera(
        self, topic: str, *, K: np.ndarray, width: int, height: int, frame_id: str, time_ns: int | None = None
    ) -> None:
        """``K`` : (3, 3) float pixels, image ``width`` x ``height`` -> ``foxglove.CameraCalibration``
        (``P = [K | 0]``, ``R = I``, plumb_bob with zero distortion)."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        message = foxglove.camera_calibration(K, width=width, height=height, frame_id=frame_id, time_ns=stamp)
        self._log_protobuf(topic, message, stamp)

    def log_transforms(
        self, topic: str, transforms: Sequence[tuple[str, str, np.ndarray]], *, time_ns: int | None = None
    ) -> None:
        """``(parent_frame, child_frame, T)`` triples, ``T`` (4, 4) float rigid pose of child in parent
        (metres) -> ``foxglove.FrameTransforms`` (translation + quaternion xyzw)."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.frame_transforms(transforms, time_ns=stamp), stamp)

    def log_poses(
        self, topic: str, parent: str, children: Sequence[str], poses: np.ndarray, *, time_ns: int | None = None
    ) -> None:
        """F frames in `parent` given as ``poses`` (F, 7) float: ``x, y, z`` (metres) and the unit quaternion
        ``qx, qy, qz, qw`` -> ``foxglove.FrameTransforms`` (`foxglove.pose_transforms`; for many frames at
        once, e.g. a simulator's bodies, without going through rotation matrices)."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.pose_transforms(parent, children, poses, time_ns=stamp), stamp)

    def log_meshes(
        self, topic: str, entities: Sequence[MeshEntity], *, frame_id: str, time_ns: int | None = None
    ) -> None:
        """Meshes placed in ``frame_id`` -> ``foxglove.SceneUpdate``, one ``SceneEntity`` each."""
        self._check_open(f"log on {topic!r}")
        stamp = _check_time(time_ns)
        self._log_protobuf(topic, foxglove.scene_update(entities, frame_id=frame_id, time_ns=stamp), stamp)
