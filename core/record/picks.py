"""The topics of a picking run (``biggrasp pick``, ``biggrasp compare --pick``) and how an attempt is logged.

Per round: ``/pick/round`` (JSON: seed, objects, how it ended), the pile's document and meshes
(``/scene/document``, ``/scene/meshes``). Per attempt, at the simulated time of each stage end and of
each pose sample (every ``PickConfig.sample_s``): the depth view the grasp was chosen in (``/camera/depth``
with ``/camera/calibration`` and ``/tf`` world -> camera), the chosen grasp and the TCP reached
(``/pick/tf``: world -> ``grasp`` and world -> ``tcp``), the arm's joint angles (``/pick/joint_states``,
JSON: ``stage``, ``time_s`` and for a sample ``sample``, its index), every object's pose and, for a
sample, every robot link's (``/pick/tf``: world -> ``object_<id>``, world -> ``iiwa_link_0`` ...
``tool_tcp``; logged right after the joint state of the same instant), and the outcome (``/pick/attempt``,
JSON: reason, detail, grasp, grip, force limit, weight, timings).
``/pick/summary`` (JSON) closes the run with the rates.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from biggrasp.record.recorder import Recorder
from biggrasp.record.topics import CAMERA_FRAME, CAMERA_INFO, DEPTH, TRANSFORMS, WORLD_FRAME

ROUND = "/pick/round"
ATTEMPT = "/pick/attempt"
JOINT_STATES = "/pick/joint_states"
PICK_TF = "/pick/tf"
SUMMARY = "/pick/summary"
GRASP_FRAME = "grasp"
TCP_FRAME = "tcp"
JOINT_NAMES = tuple(f"iiwa_joint_{k}" for k in range(1, 8))


def grasp_frame(grasp: dict) -> np.ndarray:
    """(4, 4) world pose of a recorded grasp: at O, z = the approach axis a, x the closing axis (or any)."""
    from biggrasp.grasps import approach_frames

    T = np.eye(4)
    a = np.asarray(grasp["approach"], dtype=np.float64)
    R = approach_frames(a[None])[0]
    if grasp.get("closing_axis") is not None:
        x = np.asarray(grasp["closing_axis"], dtype=np.float64)
        R = np.stack([x, np.cross(a, x), a], axis=-1)
    T[:3, :3], T[:3, 3] = R, np.asarray(grasp["point_m"], dtype=np.float64)
    return T


def stage_of(time_s: float, states: list[dict], tolerance_s: float = 1e-6) -> str:
    """The stage a moment of an attempt belongs to: that of the first stage end at or after `time_s`."""
    for state in states:
        if state["time_s"] >= time_s - tolerance_s:
            return state["stage"]
    return states[-1]["stage"] if states else ""


def _pose_messages(attempt: dict, start_ns: int) -> list[tuple[int, dict, Any]]:
    """(log time, joint-state payload, how to log its poses) of every stage end and pose sample, in time
    order (a stage end before a sample of the same instant), so that each ``/pick/tf`` of poses follows its
    joint state in the file. Stage ends carry (parent, child, (4, 4)) triples; samples (children, (F, 7))."""
    states = attempt.get("states") or []
    rows = []
    for k, state in enumerate(states):
        frames = [(WORLD_FRAME, f"object_{oid}", np.asarray(T)) for oid, T in state["objects"].items()]
        rows.append((_stamp(start_ns, state["time_s"]), 0, k, {"stage": state["stage"], "time_s": state["time_s"], "position_rad": state["q"]}, frames))
    samples = attempt.get("samples") or []
    for k, sample in enumerate(samples):
        children = list(sample["link_names"]) + [f"object_{oid}" for oid in sample["object_ids"]]
        poses = np.concatenate([np.asarray(sample["links"], dtype=np.float64).reshape(-1, 7), np.asarray(sample["objects"], dtype=np.float64).reshape(-1, 7)])
        # the last sample is the attempt's end, even where the stage before ended at the same instant (a pile
        # emptied by the attempt has nothing left to come to rest)
        stage = states[-1]["stage"] if states and k == len(samples) - 1 else stage_of(sample["time_s"], states)
        data = {"stage": stage, "sample": k, "time_s": sample["time_s"],
                "position_rad": [float(v) for v in sample["q"]]}
        rows.append((_stamp(start_ns, sample["time_s"]), 1, k, data, (children, poses)))
    rows.sort(key=lambda r: r[:3])
    return [(stamp, data, frames) for stamp, _, _, data, frames in rows]


def _stamp(start_ns: int, time_s: float) -> int:
    return start_ns + int(round(time_s * 1e9))


def log_attempt(recorder: Recorder, attempt: dict, camera, *, start_ns: int, labels: dict) -> int:
    """Log one attempt record (`biggrasp.sim.benchmark.run_round`'s) from `start_ns`; the time its last
    message got. `labels` (gripper, planner, round, attempt) go into every JSON message."""
    recorder.log_transforms(TRANSFORMS, [(WORLD_FRAME, CAMERA_FRAME, camera.T_world_camera)], time_ns=start_ns)
    recorder.log_camera(CAMERA_INFO, K=camera.K, width=camera.width, height=camera.height, frame_id=CAMERA_FRAME, time_ns=start_ns)
    recorder.log_depth(DEPTH, np.asarray(attempt["depth"], dtype=np.float32), frame_id=CAMERA_FRAME, time_ns=start_ns)
    if attempt.get("grasp") is not None:
        recorder.log_transforms(PICK_TF, [(WORLD_FRAME, GRASP_FRAME, grasp_frame(attempt["grasp"]))], time_ns=start_ns)
    last = start_ns
    for stamp, data, frames in _pose_messages(attempt, start_ns):
        recorder.log_json(JOINT_STATES, {**labels, **data, "name": list(JOINT_NAMES)}, time_ns=stamp, schema_name="biggrasp.JointStates")
        if isinstance(frames, tuple):  # a sample: PhysX's positions and quaternions as they are
            recorder.log_poses(PICK_TF, WORLD_FRAME, frames[0], frames[1], time_ns=stamp)
        else:
            recorder.log_transforms(PICK_TF, frames, time_ns=stamp)
        last = max(last, stamp)
    if attempt.get("reached_tcp_T") is not None:
        recorder.log_transforms(PICK_TF, [(WORLD_FRAME, TCP_FRAME, np.asarray(attempt["reached_tcp_T"]))], time_ns=last)
    record = {k: v for k, v in attempt.items() if k not in ("depth", "states", "samples")}
    recorder.log_json(ATTEMPT, {**labels, **record}, time_ns=last, schema_name="biggrasp.PickAttempt")
    return last
