"""The pick attempts of a run record (``biggrasp pick``, ``biggrasp compare --pick``) as typed objects.

`pick_rounds` reads a record's ``/pick/*`` topics and the pile of each round back into `PickRound` objects,
each with its `PickAttempt` objects in order: the depth view the grasp was chosen in, the grasp, the arm and
the pile at every stage end and pose sample (`PoseSample`), the TCP reached and the outcome. Records written
before pose samples were recorded (stage ends only) read the same, with empty ``samples``.

Examples
--------
>>> from biggrasp.record.pick_replay import pick_rounds
>>> from biggrasp.record.replay import open_replay
>>> for pile in pick_rounds(open_replay("runs/cham/pick.mcap")):  # doctest: +SKIP
...     for attempt in pile.attempts:
...         print(pile.round, attempt.attempt, attempt.outcome["reason"], len(attempt.samples))
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biggrasp.record.picks import ATTEMPT, GRASP_FRAME, JOINT_STATES, PICK_TF, ROUND, TCP_FRAME
from biggrasp.record.replay import EventStep, MessageStep, RecordedObject, Replay, SceneStep

__all__ = ["PickAttempt", "PickRound", "PoseSample", "pick_rounds"]

OBJECT_PREFIX = "object_"


@dataclass(frozen=True)
class PoseSample:
    """The arm and the pile at one moment of an attempt.

    Attributes
    ----------
    time_s : float
        Simulated seconds since the attempt started (None for a stage end of a record that does not hold it).
    stage : str
        The stage this moment ends (a stage end) or belongs to (a sample): ``start``, ``pre-grasp``,
        ``approach``, ``grip``, ``lift``, ``hold``, ``end``.
    q : (7,) float64
        Joint angles, radians.
    objects : dict of int to (4, 4) float64
        Pose of every object still in the pile, world frame, metres.
    links : dict of str to (4, 4) float64
        Pose of every robot link (``iiwa_link_0`` ... ``tool_tcp``), world frame; empty for a stage end.
    sample : int or None
        The sample's index within its attempt; None for a stage end.
    """

    time_s: float | None
    stage: str
    q: np.ndarray
    objects: dict[int, np.ndarray]
    links: dict[str, np.ndarray]
    sample: int | None


@dataclass
class PickAttempt:
    """One recorded attempt.

    Attributes
    ----------
    round, attempt : int
        Round index and the attempt's index within it.
    gripper, planner : str
    time_ns : int
        Log time of its first message.
    depth : (H, W) float32 or None
        The view the grasp was chosen in, metres along the optical axis.
    K : (3, 3) float64 or None
        Camera intrinsics of the view, pixels; `T_world_camera` (4, 4) its pose in world.
    grasp_T : (4, 4) float64 or None
        The grasp frame in world (at O, z the approach axis).
    reached_tcp_T : (4, 4) float64 or None
        The TCP pose reached at the grip (None when the attempt ended before it).
    states : list of PoseSample
        The stage ends, in order.
    samples : list of PoseSample
        The pose samples, in order (empty in records without them).
    outcome : dict
        The ``/pick/attempt`` payload: ``success``, ``reason``, ``detail``, ``object_id``, ``removed_id``,
        ``grasp`` ... (None until the attempt's outcome was read: an attempt cut off by the file's end).
    """

    round: int
    attempt: int
    gripper: str
    planner: str
    time_ns: int
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    T_world_camera: np.ndarray | None = None
    grasp_T: np.ndarray | None = None
    reached_tcp_T: np.ndarray | None = None
    states: list[PoseSample] = field(default_factory=list)
    samples: list[PoseSample] = field(default_factory=list)
    outcome: dict[str, Any] | None = None

    @property
    def frames(self) -> list[PoseSample]:
        """What an animation shows: the samples, or the stage ends when the record holds no samples."""
        return self.samples or self.states


@dataclass
class PickRound:
    """One recorded pile and its attempts.

    Attributes
    ----------
    round, seed : int
    gripper, planner : str
    data : dict
        The ``/pick/round`` payload (objects, end, successes, removed, seconds ...).
    document : dict or None
        The pile's scene document as recorded (``biggrasp.SceneDocument`` JSON).
    objects : dict of int to RecordedObject
        Object id -> its mesh (in its own frame) and its pose when the round started.
    attempts : list of PickAttempt
    """

    round: int
    seed: int | None
    gripper: str
    planner: str
    data: dict[str, Any]
    document: dict[str, Any] | None
    objects: dict[int, RecordedObject]
    attempts: list[PickAttempt] = field(default_factory=list)


def _object_id(entity_id: str) -> int | None:
    if entity_id.startswith(OBJECT_PREFIX) and entity_id[len(OBJECT_PREFIX):].isdigit():
        return int(entity_id[len(OBJECT_PREFIX):])
    return None


def _frames(message: Any) -> dict[str, np.ndarray]:
    from biggrasp.record.foxglove import transform_to_matrix

    return {t.child_frame_id: transform_to_matrix(t) for t in message.transforms}


def _pose(state: dict[str, Any], frames: dict[str, np.ndarray]) -> PoseSample:
    objects, links = {}, {}
    for name, T in frames.items():
        oid = _object_id(name)
        if oid is not None:
            objects[oid] = T
        else:
            links[name] = T
    sample = state.get("sample")
    return PoseSample(time_s=state.get("time_s"), stage=str(state.get("stage", "")), q=np.asarray(state.get("position_rad") or [], dtype=np.float64),
                      objects=objects, links=links if sample is not None else {}, sample=sample if isinstance(sample, int) else None)


def pick_rounds(replay: Replay) -> Iterator[PickRound]:
    """Every recorded round of a pick record, with its attempts, in record order.

    A record cut short yields the rounds it holds; an attempt whose outcome was not recorded is left out.
    Records of other commands yield nothing.
    """
    pending_scene: SceneStep | None = None
    current: PickRound | None = None
    attempt: PickAttempt | None = None
    joint_state: dict[str, Any] | None = None
    for step in replay.steps():
        if isinstance(step, SceneStep):
            if step.document is not None:
                pending_scene = step
            elif "depth" in step.images and current is not None:
                attempt = PickAttempt(round=current.round, attempt=len(current.attempts), gripper=current.gripper, planner=current.planner,
                                      time_ns=step.time_ns, depth=step.images["depth"], K=step.K, T_world_camera=step.T_world_camera)
        elif isinstance(step, EventStep):
            data = step.data
            if step.topic == ROUND:
                if current is not None:
                    yield current
                objects = {}
                if pending_scene is not None:
                    for o in pending_scene.objects:
                        oid = _object_id(o.id)
                        if oid is not None:
                            objects[oid] = o
                current = PickRound(round=int(data.get("round", 0)), seed=data.get("seed"), gripper=str(data.get("gripper", "")),
                                    planner=str(data.get("planner", "")), data=data,
                                    document=pending_scene.document if pending_scene is not None else None, objects=objects)
                pending_scene, attempt = None, None
            elif step.topic == JOINT_STATES and attempt is not None:
                joint_state = data
            elif step.topic == ATTEMPT and attempt is not None and current is not None:
                attempt.attempt = int(data.get("attempt", attempt.attempt))
                attempt.outcome = data
                current.attempts.append(attempt)
                attempt = None
        elif isinstance(step, MessageStep) and step.topic == PICK_TF and attempt is not None:
            frames = _frames(step.data)
            if GRASP_FRAME in frames:
                attempt.grasp_T = frames[GRASP_FRAME]
            elif TCP_FRAME in frames:
                attempt.reached_tcp_T = frames[TCP_FRAME]
            elif joint_state is not None:
                pose = _pose(joint_state, frames)
                (attempt.samples if pose.sample is not None else attempt.states).append(pose)
                joint_state = None
    if current is not None:
        yield current
