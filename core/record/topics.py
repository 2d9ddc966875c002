"""The topics under which scenes and views are recorded, shared by every command (and by replay).

Frames: ``world`` (table plane z = 0) and ``camera`` (OpenCV optical frame of the overhead camera).
"""

from __future__ import annotations

from biggrasp.record.foxglove import MeshEntity
from biggrasp.record.recorder import Recorder
from biggrasp.render.view import RenderedView
from biggrasp.scene.scene import Scene

WORLD_FRAME = "world"
CAMERA_FRAME = "camera"

SCENE_DOCUMENT = "/scene/document"
SCENE_MESHES = "/scene/meshes"
TRANSFORMS = "/tf"
CAMERA_INFO = "/camera/calibration"
DEPTH = "/camera/depth"
DEPTH_NOISY = "/camera/depth_noisy"
MASK = "/camera/mask"
OBJECT_IDS = "/camera/object_ids"


def _colour(object_id: int) -> tuple[float, float, float, float]:
    """A stable, distinct colour per object id (golden-ratio hue steps)."""
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((object_id * 0.618034) % 1.0, 0.55, 0.9)
    return (r, g, b, 1.0)


def log_scene(recorder: Recorder, scene: Scene, *, time_ns: int) -> None:
    """The scene document (JSON) and its object meshes at their poses (Foxglove SceneUpdate)."""
    recorder.log_json(SCENE_DOCUMENT, scene.document.model_dump(mode="json"), time_ns=time_ns, schema_name="biggrasp.SceneDocument")
    entities = [
        MeshEntity(
            id=f"object_{obj.id}",
            vertices=model.vertices,
            faces=model.faces,
            pose=obj.T,
            rgba=_colour(obj.id),
            metadata={"name": obj.name, "layer": str(obj.layer), "mass_kg": f"{obj.mass_kg:.4f}"},
        )
        for obj, model in zip(scene.document.objects, scene.models)
    ]
    recorder.log_meshes(SCENE_MESHES, entities, frame_id=WORLD_FRAME, time_ns=time_ns)


def log_view(recorder: Recorder, view: RenderedView, *, time_ns: int, noisy_depth=None) -> None:
    """Camera pose and calibration, depth (clean and, if given, noisy), foreground mask and object ids."""
    cam = view.camera
    recorder.log_transforms(TRANSFORMS, [(WORLD_FRAME, CAMERA_FRAME, cam.T_world_camera)], time_ns=time_ns)
    recorder.log_camera(CAMERA_INFO, K=cam.K, width=cam.width, height=cam.height, frame_id=CAMERA_FRAME, time_ns=time_ns)
    recorder.log_depth(DEPTH, view.depth, frame_id=CAMERA_FRAME, time_ns=time_ns)
    if noisy_depth is not None:
        recorder.log_depth(DEPTH_NOISY, noisy_depth, frame_id=CAMERA_FRAME, time_ns=time_ns)
    recorder.log_mask(MASK, view.mask, frame_id=CAMERA_FRAME, time_ns=time_ns)
    recorder.log_ids(OBJECT_IDS, view.object_ids, frame_id=CAMERA_FRAME, time_ns=time_ns)


def label_topic(gripper: str, name: str) -> str:
    return f"/labels/{gripper}/{name}"


def label_topics(name: str, array, spec=None) -> list[str]:
    """The topic name of each channel of map `name`: the name itself for an (H, W) map, else ``<name>_<channel>``
    with the channel names its `MapSpec` declares (0..C-1 without one)."""
    import numpy as np

    shape = np.shape(array)
    if len(shape) == 2:
        return [name]
    channels = int(np.prod(shape[:-2]))
    labels = spec.channel_labels() if spec is not None and spec.channels == channels else tuple(str(k) for k in range(channels))
    return [f"{name}_{label}" for label in labels]


def log_labels(recorder: Recorder, gripper: str, labels, *, time_ns: int) -> None:
    """The label mask, and every channel of every map as a 32FC1 image (``/labels/<gripper>/<map>`` for an
    (H, W) map, ``/labels/<gripper>/<map>_<channel>`` per channel of a (C, H, W) one, `label_topics`)."""
    import numpy as np

    recorder.log_mask(label_topic(gripper, "mask"), labels.mask, frame_id=CAMERA_FRAME, time_ns=time_ns)
    for name, array in labels.maps.items():
        array = np.asarray(array, dtype=np.float32)
        h, w = array.shape[-2:]
        channels = array.reshape(-1, h, w)
        for topic, channel in zip(label_topics(name, array, labels.specs.get(name)), channels):
            recorder.log_depth(label_topic(gripper, topic), np.ascontiguousarray(channel), frame_id=CAMERA_FRAME, time_ns=time_ns)
