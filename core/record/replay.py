"""Read a run record back as typed steps: what the run was (`RunSummary`) and what it recorded, in order.

`open_replay` checks that a file is a biggrasp run record and returns a `Replay`; `Replay.steps` groups the
record's messages into steps. Messages logged at one instant form one step:

`SceneStep`
    ``/scene/document``, ``/scene/meshes``, ``/tf`` and ``/camera/*`` of one instant: the scene document, its
    object meshes at their poses, the camera and its images.
`LabelStep`
    ``/labels/<gripper>/*`` images of one instant: one gripper's label mask and map channels.
`EventStep`
    one message of any JSON topic (``/run/info``, ``/events``, ``/generate/shard``, ``/labels/stats`` and any
    other, known or not).
`ImageStep`
    one ``foxglove.RawImage`` on any other topic.
`MessageStep`
    one message of any other protobuf topic, decoded but not interpreted.

A record cut short by a crash replays up to its last complete chunk (`Replay.truncated`); one cut before its
first message was complete holds nothing to replay and is refused. A record damaged in its middle replays up
to the damage (`Replay.damage` says where it stopped).

Examples
--------
>>> from biggrasp.record.replay import LabelStep, SceneStep, open_replay
>>> run = open_replay("out/demo/demo.mcap")  # doctest: +SKIP
>>> run.summary.command, run.summary.status, run.summary.duration_s  # doctest: +SKIP
('demo', 'ok', 31.2)
>>> for step in run.steps():  # doctest: +SKIP
...     if isinstance(step, SceneStep):
...         depth = step.images["depth"]  # (H, W) float32, metres along the optical axis
...     elif isinstance(step, LabelStep):
...         quality = step.channels["quality"]  # (H, W) float32, the gripper's quality map
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np

from biggrasp.errors import RecordError
from biggrasp.record.reader import (
    MAGIC,
    RAW_IMAGE,
    DamagedRecordError,
    RecordedImage,
    RecordMessage,
    RunRecord,
    TopicInfo,
    image_to_array,
)
from biggrasp.record.recorder import RECORD_FORMAT_VERSION

__all__ = [
    "EventStep",
    "ImageStep",
    "LabelStep",
    "MessageStep",
    "RecordedObject",
    "Replay",
    "RunSummary",
    "SceneStep",
    "Step",
    "open_replay",
]

WRITER_PREFIX = "biggrasp/"
"""The MCAP header's ``library`` field of every record `Recorder` writes starts with this."""

LABELS_PREFIX = "/labels/"
CAMERA_PREFIX = "/camera/"

# the topics of `biggrasp.record.topics.log_scene` and `log_view` (named here so that reading a record does
# not import the scene and render packages)
SCENE_DOCUMENT = "/scene/document"
SCENE_MESHES = "/scene/meshes"
TRANSFORMS = "/tf"
CAMERA_INFO = "/camera/calibration"
SCENE_TOPICS = frozenset({SCENE_DOCUMENT, SCENE_MESHES, TRANSFORMS, CAMERA_INFO})
RUN_INFO = "/run/info"
RUN_END = "/run/end"

Status = Literal["ok", "error", "unfinished"]


@dataclass(frozen=True)
class RunSummary:
    """What a run was: the ``/run/info`` and ``/run/end`` of its record and what the file holds.

    Attributes
    ----------
    path : Path
    size_bytes : int
    writer : str or None
        The MCAP header's library field (``"biggrasp/0.x mcap-python/..."``).
    command, argv, seed, config, versions, hostname, start_time, format_version
        As ``/run/info`` holds them; None (and empty) when the record holds no readable ``/run/info``.
    status : {"ok", "error", "unfinished"}
        ``/run/end``'s status; "unfinished" when the record has no ``/run/end`` (a crash or a cut file).
    error : str or None
        ``/run/end``'s error text.
    duration_s : float or None
        ``/run/end``'s duration; for an unfinished run, the span of its recorded messages.
    truncated : bool
        The file has no valid footer: it was cut (a crash) and is read up to its last complete chunk.
    topics : list of TopicInfo
        Every topic with its schema and message count (as far as the file is readable).
    """

    path: Path
    size_bytes: int
    writer: str | None
    command: str | None
    argv: list[str]
    seed: int | None
    config: dict[str, Any]
    versions: dict[str, str | None]
    hostname: str | None
    start_time: str | None
    format_version: int | None
    status: Status
    error: str | None
    duration_s: float | None
    truncated: bool
    topics: list[TopicInfo]
    start_ns: int | None = None

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics)

    def as_json(self) -> dict[str, Any]:
        """The summary as plain JSON data."""
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "writer": self.writer,
            "command": self.command,
            "argv": self.argv,
            "seed": self.seed,
            "config": self.config,
            "versions": self.versions,
            "hostname": self.hostname,
            "start_time": self.start_time,
            "format_version": self.format_version,
            "status": self.status,
            "error": self.error,
            "duration_s": self.duration_s,
            "truncated": self.truncated,
            "messages": self.message_count,
            "topics": [
                {"topic": t.topic, "schema": t.schema_name, "encoding": t.message_encoding, "messages": t.message_count}
                for t in self.topics
            ],
        }


@dataclass(frozen=True)
class RecordedObject:
    """One object of a recorded ``/scene/meshes`` update.

    Attributes
    ----------
    id : str
        Entity id (``object_<k>`` for scene object k).
    frame_id : str
        Frame the pose is in (``world``).
    pose : (4, 4) float64
        Rigid pose of the mesh frame in `frame_id`, metres.
    vertices : (V, 3) float64
        Metres, in the mesh frame.
    faces : (F, 3) int64
        Vertex indices.
    metadata : dict of str
        E.g. ``name``, ``layer``, ``mass_kg``.
    """

    id: str
    frame_id: str
    pose: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    metadata: dict[str, str]


@dataclass(frozen=True)
class SceneStep:
    """A scene and its view, logged at one instant.

    Attributes
    ----------
    time_ns : int
        Log time, nanoseconds since the Unix epoch.
    document : dict or None
        The scene document (``biggrasp.SceneDocument`` JSON; `scene_document` parses it); None when only the
        view was recorded (``generate`` records scene 0 as stored).
    objects : list of RecordedObject
        The object meshes at their poses (``/scene/meshes``).
    K : (3, 3) float64 or None
        Camera intrinsics, pixels (``/camera/calibration``).
    width, height : int or None
        Image size, pixels.
    T_world_camera : (4, 4) float64 or None
        Pose of the camera (OpenCV optical frame) in ``world`` (``/tf``).
    images : dict of str to ndarray
        By topic name below ``/camera/``: ``depth`` (H, W) float32 metres along the optical axis (0 where no
        surface), ``depth_noisy`` (H, W) float32 metres, ``mask`` (H, W) bool foreground, ``object_ids``
        (H, W) uint16 (0 the table); other ``/camera/*`` images as recorded.
    """

    time_ns: int
    document: dict[str, Any] | None = None
    objects: list[RecordedObject] = field(default_factory=list)
    K: np.ndarray | None = None
    width: int | None = None
    height: int | None = None
    T_world_camera: np.ndarray | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)

    def scene_document(self):
        """The document as a `biggrasp.scene.document.SceneDocument` (validated; `SceneError` when it is not)."""
        if self.document is None:
            raise RecordError("this scene step holds no /scene/document (only its view was recorded)")
        from pydantic import ValidationError

        from biggrasp.config import format_validation_error
        from biggrasp.errors import SceneError
        from biggrasp.scene.document import SceneDocument

        try:
            return SceneDocument.model_validate(self.document)
        except ValidationError as err:
            raise SceneError("recorded /scene/document: " + format_validation_error(err, "SceneDocument")) from None


@dataclass(frozen=True)
class LabelStep:
    """One gripper's label maps, logged at one instant (``/labels/<gripper>/<name>``).

    Attributes
    ----------
    time_ns : int
    gripper : str
    mask : (H, W) bool or None
        Pixels that were labelled (``/labels/<gripper>/mask``).
    channels : dict of str to (H, W) ndarray
        Every recorded channel by its topic's last part: a one-channel map under its name (``quality``), a
        map of C channels as C entries ``<map>_<channel>`` (``direction_x`` ...), as its `MapSpec` names them.
        float32 (masks: bool).
    """

    time_ns: int
    gripper: str
    mask: np.ndarray | None
    channels: dict[str, np.ndarray]

    def maps(self, specs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The maps as the gripper returns them, from its `MapSpec`s (``definition.maps(spec)``): an (H, W)
        array per one-channel map and a (C, H, W) one per map of C channels; maps whose channels were not all
        recorded (``generate`` records only ``quality``) are left out."""
        maps: dict[str, np.ndarray] = {}
        for name, spec in specs.items():
            names = channel_names(name, spec)
            if all(n in self.channels for n in names):
                arrays = [self.channels[n] for n in names]
                maps[name] = arrays[0] if spec.channels == 1 else np.stack(arrays)
        return maps


@dataclass(frozen=True)
class EventStep:
    """One JSON message: run info and end, events, summaries, statistics, any JSON topic.

    Attributes
    ----------
    time_ns : int
    topic : str
    schema_name : str
        The JSON schema's title (``biggrasp.Event`` ...).
    data : dict
    """

    time_ns: int
    topic: str
    schema_name: str
    data: dict[str, Any]


@dataclass(frozen=True)
class ImageStep:
    """A ``foxglove.RawImage`` on a topic outside ``/camera/`` and ``/labels/``.

    Attributes
    ----------
    time_ns : int
    topic : str
    image : ndarray
        As `image_to_array` returns it (``mono8`` masks stay 0 / 255 uint8).
    frame_id : str
    """

    time_ns: int
    topic: str
    image: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class MessageStep:
    """A message of a protobuf topic that replay does not interpret (its decoded message is kept)."""

    time_ns: int
    topic: str
    schema_name: str
    data: Any


Step = Union[SceneStep, LabelStep, EventStep, ImageStep, MessageStep]


def channel_names(name: str, spec: Any) -> list[str]:
    """The recorded channel names of map `name` from its `MapSpec`: ``[name]`` for one channel, else
    ``<name>_<channel>`` per channel (as `biggrasp.record.topics.label_topics` writes them)."""
    if spec.channels == 1:
        return [name]
    return [f"{name}_{label}" for label in spec.channel_labels()]


def _header_library(data: bytes) -> str | None:
    """The ``library`` string of the MCAP header record that follows the magic, or None when it is cut."""
    start = len(MAGIC)
    if len(data) < start + 9 or data[start] != 0x01:  # opcode 1: Header
        return None
    (length,) = struct.unpack_from("<Q", data, start + 1)
    body = data[start + 9 : start + 9 + length]
    if len(body) < length or length < 8:
        return None
    (profile_length,) = struct.unpack_from("<I", body, 0)
    offset = 4 + profile_length
    if offset + 4 > len(body):
        return None
    (library_length,) = struct.unpack_from("<I", body, offset)
    library = body[offset + 4 : offset + 4 + library_length]
    if len(library) < library_length:
        return None
    return library.decode("utf-8", errors="replace")


def objects_of_update(update: Any) -> list[RecordedObject]:
    """The objects of a decoded ``foxglove.SceneUpdate`` (one per triangle list of each entity)."""
    from biggrasp.record.foxglove import transform_to_matrix
    from biggrasp.record.wire import triangle_points

    primitives = [triangles for entity in update.entities for triangles in entity.triangles]
    points = iter(triangle_points(primitives))
    objects = []
    for entity in update.entities:
        for triangles in entity.triangles:
            vertices = next(points)
            faces = np.asarray(triangles.indices, dtype=np.int64).reshape(-1, 3)
            objects.append(
                RecordedObject(
                    id=entity.id,
                    frame_id=entity.frame_id,
                    pose=transform_to_matrix(triangles.pose),
                    vertices=vertices,
                    faces=faces,
                    metadata={kv.key: kv.value for kv in entity.metadata},
                )
            )
    return objects


def _image(message: RecordMessage) -> np.ndarray:
    array = message.data.array if isinstance(message.data, RecordedImage) else image_to_array(message.data)
    if message.data.encoding in ("mono8", "8UC1") and (message.topic.endswith("/mask") or message.topic == CAMERA_PREFIX + "mask"):
        return array > 0
    return array


def _scene_step(messages: list[RecordMessage]) -> SceneStep:
    from biggrasp.record.foxglove import transform_to_matrix

    document, objects, K, width, height, T = None, [], None, None, None, None
    images: dict[str, np.ndarray] = {}
    for m in messages:
        if m.topic == SCENE_DOCUMENT:
            document = m.data
        elif m.topic == SCENE_MESHES:
            objects = objects_of_update(m.data)
        elif m.topic == TRANSFORMS:
            for transform in m.data.transforms:
                if transform.child_frame_id == "camera":
                    T = transform_to_matrix(transform)
        elif m.topic == CAMERA_INFO:
            K = np.asarray(m.data.K, dtype=np.float64).reshape(3, 3)
            width, height = int(m.data.width), int(m.data.height)
        else:
            images[m.topic[len(CAMERA_PREFIX) :]] = _image(m)
    return SceneStep(time_ns=messages[0].log_time_ns, document=document, objects=objects, K=K, width=width, height=height,
                     T_world_camera=T, images=images)


def _label_step(gripper: str, messages: list[RecordMessage]) -> LabelStep:
    mask, channels = None, {}
    for m in messages:
        name = m.topic.rsplit("/", 1)[1]
        if name == "mask":
            mask = _image(m)
        else:
            channels[name] = _image(m)
    return LabelStep(time_ns=messages[0].log_time_ns, gripper=gripper, mask=mask, channels=channels)


def _group_key(message: RecordMessage) -> tuple[str, str] | None:
    """Which multi-message step a message belongs to, or None for a step of its own."""
    if message.topic in SCENE_TOPICS or (message.topic.startswith(CAMERA_PREFIX) and message.schema_name == RAW_IMAGE):
        return ("scene", "")
    if message.topic.startswith(LABELS_PREFIX) and message.schema_name == RAW_IMAGE:
        parts = message.topic.split("/")
        if len(parts) == 4 and parts[2] and parts[3]:
            return ("labels", parts[2])
    return None


def _steps_of_instant(messages: list[RecordMessage]) -> Iterator[Step]:
    """The steps of messages logged at one instant, in the order their first message was logged."""
    groups: dict[Any, list[RecordMessage]] = {}
    for index, m in enumerate(messages):
        key = _group_key(m)
        groups.setdefault(key if key is not None else index, []).append(m)
    for key, group in groups.items():
        if key == ("scene", ""):
            yield _scene_step(group)
        elif isinstance(key, tuple):
            yield _label_step(key[1], group)
        else:
            m = group[0]
            if isinstance(m.data, dict):
                yield EventStep(time_ns=m.log_time_ns, topic=m.topic, schema_name=m.schema_name, data=m.data)
            elif m.schema_name == RAW_IMAGE:
                image = m.data.array if isinstance(m.data, RecordedImage) else image_to_array(m.data)
                yield ImageStep(time_ns=m.log_time_ns, topic=m.topic, image=image, frame_id=m.data.frame_id)
            else:
                yield MessageStep(time_ns=m.log_time_ns, topic=m.topic, schema_name=m.schema_name, data=m.data)


class Replay:
    """A biggrasp run record opened for replay; use `open_replay`.

    Attributes
    ----------
    record : RunRecord
        The underlying reader.
    summary : RunSummary
    damage : str or None
        Set after `steps` stopped early at a damaged chunk of an otherwise complete file: where and why.
    """

    def __init__(self, path: Path, record: RunRecord, summary: RunSummary) -> None:
        self.path = path
        self.record = record
        self.summary = summary
        self.damage: str | None = None

    @property
    def truncated(self) -> bool:
        return self.summary.truncated

    def messages(self, topics: Iterable[str] | None = None, *, image_arrays: bool = False) -> Iterator[RecordMessage]:
        """The decoded messages (`RunRecord.messages`), stopping at damage (then `damage` says where)."""
        try:
            yield from self.record.messages(topics, image_arrays=image_arrays)
        except DamagedRecordError as err:
            self.damage = str(err)

    def steps(self, topics: Iterable[str] | None = None) -> Iterator[Step]:
        """The record's steps in log-time order (file order for a truncated file).

        Parameters
        ----------
        topics : iterable of str, optional
            Only messages of these topics (default all).
        """
        instant: list[RecordMessage] = []
        for message in self.messages(topics, image_arrays=True):
            if instant and message.log_time_ns != instant[0].log_time_ns:
                yield from _steps_of_instant(instant)
                instant = []
            instant.append(message)
        if instant:
            yield from _steps_of_instant(instant)


def _run_messages(record: RunRecord) -> tuple[dict[str, Any] | None, int | None, dict[str, Any] | None, int | None, list[TopicInfo], DamagedRecordError | None]:
    """(run info, its log time, run end, the last log time of a JSON message, topics, the damage that stopped
    the read or None) of a record.

    A complete file answers from its index and summary; a cut one takes two passes over its chunks (the topic
    scan, then the JSON messages), however many images it holds. Stops at damage, and returns it.
    """
    info = start = end = last = damage = None
    try:
        topics = record.topics()
    except DamagedRecordError as err:
        topics, damage = [], err
    if record.truncated:
        wanted = [t.topic for t in topics if t.message_encoding == "json"]
    else:
        wanted = [t for t in (RUN_INFO, RUN_END) if any(i.topic == t for i in topics)]
    if not wanted:
        return None, None, None, None, topics, damage
    try:
        for message in record.messages(wanted):
            if not isinstance(message.data, dict):
                continue
            if message.topic == RUN_INFO and info is None:
                info, start = message.data, message.log_time_ns
            elif message.topic == RUN_END and end is None:
                end = message.data
            last = message.log_time_ns if last is None else max(last, message.log_time_ns)
    except DamagedRecordError as err:
        damage = err
    return info, start, end, last, topics, damage


def open_replay(path: str | Path) -> Replay:
    """Open a biggrasp run record for replay.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file written by biggrasp, complete or cut short.

    Raises
    ------
    RecordError
        The path is missing or a folder, the file is empty or not MCAP, an MCAP file another program wrote,
        a record cut short before its first message was complete (nothing to replay), or a record of a newer
        format than this biggrasp reads.
    """
    path = Path(path)
    if path.is_dir():
        raise RecordError(f"{path} is a folder, not a run record (give the .mcap file inside it)")
    try:
        with open(path, "rb") as file:
            head = file.read(1 << 16)
            size = file.seek(0, io.SEEK_END)
    except FileNotFoundError:
        raise RecordError(f"{path}: no such run record") from None
    except OSError as err:
        raise RecordError(f"{path}: cannot read the run record ({err.strerror or err})") from None
    if size == 0:
        raise RecordError(f"{path} is empty (0 bytes), not a run record")
    if size < len(MAGIC) and MAGIC.startswith(head):
        raise RecordError(_nothing_to_replay(path, size, "cut inside the MCAP magic"))
    if not head.startswith(MAGIC):
        raise RecordError(f"{path} is not an MCAP file (its first bytes are {head[:8]!r})")
    library = _header_library(head)
    if library is not None and not library.startswith(WRITER_PREFIX):
        raise RecordError(f"{path} is an MCAP file written by {library or 'an unnamed program'!r}, not a biggrasp run record")
    record = RunRecord(path)
    summary = _summary(path, size, library, record, truncated=record.truncated)
    if summary.message_count == 0:  # a complete file always holds /run/info (`_summary` refuses one without)
        damage = record.first_chunk_damage() if library is not None else None
        if damage is not None:  # a whole first chunk that does not read, not a run stopped before writing it
            raise RecordError(_first_chunk_unreadable(path, size, damage))
        where = ("only the MCAP magic" if size == len(MAGIC) else "cut inside its MCAP header" if library is None
                 else "no whole, readable chunk after its header")
        raise RecordError(_nothing_to_replay(path, size, where))
    if summary.format_version is not None and summary.format_version > RECORD_FORMAT_VERSION:
        raise RecordError(
            f"{path}: record format {summary.format_version} is newer than this biggrasp reads ({RECORD_FORMAT_VERSION}); update biggrasp"
        )
    return Replay(path, record, summary)


def _first_chunk_unreadable(path: Path, size: int, reason: str) -> str:
    return (f"{path}: its first chunk cannot be read ({reason}), so the record holds no complete message ({size} bytes); "
            "nothing to replay (the file was damaged after it was written)")


def _nothing_to_replay(path: Path, size: int, where: str) -> str:
    return (f"{path}: a run record with no complete message ({size} bytes, {where}); nothing to replay (the run stopped "
            "before its first chunk was written, or the copy is partial)")


def _summary(path: Path, size: int, library: str | None, record: RunRecord, *, truncated: bool) -> RunSummary:
    info, start_ns, end, last_ns, topics, damage = _run_messages(record)
    if info is None and damage is not None and damage.messages == 0:
        raise RecordError(_first_chunk_unreadable(path, size, damage.reason))
    if info is None and library is not None and not truncated:
        raise RecordError(f"{path}: a complete MCAP file without /run/info, not a biggrasp run record")
    info = info or {}
    if end is not None:
        status, error, duration = end.get("status", "ok"), end.get("error"), end.get("duration_s")
    else:
        status, error = "unfinished", None
        duration = (last_ns - start_ns) / 1e9 if start_ns is not None and last_ns is not None else None
    return RunSummary(
        path=path,
        size_bytes=size,
        writer=library,
        command=info.get("command"),
        argv=list(info.get("argv") or []),
        seed=info.get("seed"),
        config=dict(info.get("config") or {}),
        versions=dict(info.get("versions") or {}),
        hostname=info.get("hostname"),
        start_time=info.get("start_time"),
        format_version=info.get("format_version"),
        status=status if status in ("ok", "error") else "unfinished",
        error=error,
        duration_s=duration,
        truncated=truncated,
        topics=topics,
        start_ns=start_ns,
    )
