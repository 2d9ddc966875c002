"""Foxglove compatibility of every command's record, checked with an independent reader (the mcap library's
reader and the mcap_protobuf decoders, not biggrasp's RunRecord), and what outside readers do with a cut file."""

from __future__ import annotations

import io
import json
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory

from biggrasp.record import RunRecord

TINY = "clutter: {min_objects: 2, max_objects: 3}\ncamera: {width_px: 40, height_px: 40}\n"
RAW_IMAGE_BYTES = {"32FC1": 4, "16UC1": 2, "mono16": 2, "mono8": 1, "8UC1": 1, "rgb8": 3}


def well_known_foxglove_schemas() -> set[str]:
    """``foxglove.<Name>`` for every message module of foxglove_schemas_protobuf."""
    import foxglove_schemas_protobuf

    names = {m.name[: -len("_pb2")] for m in pkgutil.iter_modules(foxglove_schemas_protobuf.__path__) if m.name.endswith("_pb2")}
    return {f"foxglove.{name}" for name in names}


@pytest.fixture(scope="module")
def records(tmp_path_factory, server) -> dict[str, Path]:
    """One record of every command that writes one, on small built-in scenes."""
    import trimesh

    d = tmp_path_factory.mktemp("foxglove")
    (d / "tiny.yaml").write_text(TINY)
    trimesh.creation.cylinder(radius=0.02, height=0.05, sections=32).export(d / "cylinder.stl")
    small = ["--config", str(d / "tiny.yaml"), "--settle", "none"]
    commands = {
        "scene": ["scene", "--out", d / "scene.json", "--seed", "2", *small],
        "render": ["render", d / "scene.json", "--out", d / "view.npz"],
        "label": ["label", d / "scene.json", "--gripper", "suction", "--out", d / "cup.npz"],
        "demo": ["demo", "--out", d / "demo", "--scenes", "1", "--grippers", "jaw,chameleon_dhef", *small],
        "generate": ["generate", "--out", d / "ds", "--scenes", "1", "--grippers", "jaw", "--workers", "1", *small],
        "grasp": ["grasp", "--gripper", "chameleon_dhef", "--mesh", d / "cylinder.stl", "--at", "0", "0", "--record", d / "grasp.mcap"],
        "compare": ["compare", "--out", d / "cmp", "--grippers", "jaw", "--scenes", "1", "--pictures", "0", *small],
    }
    for name, argv in commands.items():
        reply = server.run([str(a) for a in argv])
        assert reply is not None and reply["code"] == 0, f"{name}: {reply and reply['stderr'][-1500:]}"
    return {
        "scene": d / "scene.mcap", "render": d / "view.mcap", "label": d / "cup.mcap", "demo": d / "demo" / "demo.mcap",
        "generate": next((d / "ds").glob("generate-*.mcap")), "grasp": d / "grasp.mcap", "compare": d / "cmp" / "compare.mcap",
        "_dir": d,
    }


COMMANDS = ["scene", "render", "label", "demo", "generate", "grasp", "compare"]


def independent(path: Path):
    """(summary, [(schema, channel, message, decoded)]) through the mcap library alone: protobuf messages decoded
    by mcap_protobuf, JSON messages by json.loads."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        out = []
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                out.append((schema, channel, message, json.loads(message.data)))
        proto = [c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"]
        if proto:
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=proto, log_time_order=True):
                out.append((schema, channel, message, decoded))
    return summary, out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_message_decodes_with_the_mcap_library_and_protobuf_schemas_are_foxglove(records, command):
    from google.protobuf.json_format import MessageToDict

    summary, messages = independent(records[command])
    counts = summary.statistics.channel_message_counts
    assert len(messages) == sum(counts.values()) == summary.statistics.message_count > 0
    known = well_known_foxglove_schemas()
    for schema in summary.schemas.values():
        if schema.encoding == "protobuf":
            assert schema.name in known, f"{command}: {schema.name} is not a well-known Foxglove schema"
        else:
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object", schema.name
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == ("protobuf" if schema.encoding == "protobuf" else "json"), channel.topic
    import importlib

    for schema, channel, message, decoded in messages:
        if schema.encoding != "protobuf":
            assert isinstance(decoded, dict)
            continue
        assert decoded.DESCRIPTOR.full_name == schema.name
        name = schema.name.split(".", 1)[1]
        reference = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
        assert MessageToDict(reference.FromString(message.data)) == MessageToDict(decoded), channel.topic


def by_topic(messages):
    table: dict[str, list] = {}
    for schema, channel, message, decoded in messages:
        table.setdefault(channel.topic, []).append((schema, message, decoded))
    return table


@pytest.mark.parametrize("command", ["render", "label", "demo", "generate"])
def test_images_calibration_and_tf_are_consistent(records, command):
    _, messages = independent(records[command])
    topics = by_topic(messages)
    assert "/tf" in topics and "/camera/calibration" in topics and "/camera/depth" in topics
    for _, message, tf in topics["/tf"]:
        pairs = [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms]
        assert ("world", "camera") in pairs
        for t in tf.transforms:
            q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w])
            assert abs(np.linalg.norm(q) - 1.0) < 1e-9
    for _, message, cal in topics["/camera/calibration"]:
        K = np.array(cal.K).reshape(3, 3)
        assert cal.frame_id == "camera" and cal.distortion_model == "plumb_bob" and list(cal.D) == [0.0] * 5
        assert np.array_equal(np.array(cal.P).reshape(3, 4), np.hstack([K, np.zeros((3, 1))]))
        assert np.array_equal(np.array(cal.R).reshape(3, 3), np.eye(3))
        assert K[0, 0] > 0 and K[2, 2] == 1.0
    width, height = topics["/camera/calibration"][0][2].width, topics["/camera/calibration"][0][2].height
    images = 0
    for topic, items in topics.items():
        for schema, message, decoded in items:
            if schema.name != "foxglove.RawImage":
                continue
            images += 1
            assert decoded.encoding in RAW_IMAGE_BYTES, (topic, decoded.encoding)
            assert (decoded.width, decoded.height) == (width, height), topic
            assert decoded.step == decoded.width * RAW_IMAGE_BYTES[decoded.encoding] and len(decoded.data) == decoded.step * decoded.height
            assert decoded.frame_id == "camera" and decoded.timestamp.ToNanoseconds() == message.log_time, topic
    assert images >= 4


def test_render_record_matches_its_arrays(records):
    """The independent reader's camera pose, intrinsics and depth are the render's own."""
    _, messages = independent(records["render"])
    topics = by_topic(messages)
    with np.load(records["_dir"] / "view.npz") as view:
        T = np.eye(4)
        (tf,) = [t for _, _, m in topics["/tf"] for t in m.transforms if t.child_frame_id == "camera"]
        from scipy.spatial.transform import Rotation

        T[:3, :3] = Rotation.from_quat([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]).as_matrix()
        T[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
        assert np.allclose(T, view["T_world_camera"], atol=1e-12)
        assert np.array_equal(np.array(topics["/camera/calibration"][0][2].K).reshape(3, 3), view["K"])
        depth = topics["/camera/depth"][0][2]
        pixels = np.frombuffer(depth.data, dtype="<f4").reshape(depth.height, depth.width)
        assert np.array_equal(pixels, view["depth"], equal_nan=True)


@pytest.mark.parametrize("command", ["scene", "render", "label", "demo"])
def test_scene_update_places_every_object_in_world(records, command):
    _, messages = independent(records[command])
    topics = by_topic(messages)
    documents = [d for _, _, d in topics["/scene/document"]]
    updates = [u for _, _, u in topics["/scene/meshes"]]
    assert len(documents) == len(updates) >= 1
    for document, update in zip(documents, updates):
        ids = [e.id for e in update.entities]
        assert ids == [f"object_{o['id']}" for o in document["objects"]] and len(set(ids)) == len(ids)
        for entity, placed in zip(update.entities, document["objects"]):
            assert entity.frame_id == "world" and len(entity.triangles) == 1
            triangles = entity.triangles[0]
            assert len(triangles.indices) % 3 == 0 and max(triangles.indices) < len(triangles.points)
            assert triangles.color.a > 0
            p = triangles.pose.position
            assert np.allclose([p.x, p.y, p.z], np.array(placed["pose"])[:3, 3], atol=1e-12)
            assert {kv.key for kv in entity.metadata} >= {"name", "layer", "mass_kg"}


def test_outside_readers_on_a_cut_record(records, tmp_path):
    """What docs/mcap.md tells users: on a record cut short, the mcap library's indexed reader and its
    non-seeking reader in log-time order return nothing, and only ``NonSeekingReader(...).iter_messages(
    log_time_order=False)`` returns the messages of the complete chunks, then raises at the cut."""
    data = records["demo"].read_bytes()
    for k in (3, 6, 9):
        cut = data[: len(data) * k // 10]
        path = tmp_path / "cut.mcap"
        path.write_bytes(cut)
        ours = [(m.topic, m.log_time_ns) for m in RunRecord(path).messages()]
        assert ours
        with pytest.raises(McapError):
            list(make_reader(io.BytesIO(cut)).iter_messages())
        with pytest.raises(McapError):
            list(NonSeekingReader(io.BytesIO(cut)).iter_messages())
        prefix = []
        with pytest.raises(McapError):
            for _, channel, message in NonSeekingReader(io.BytesIO(cut)).iter_messages(log_time_order=False):
                prefix.append((channel.topic, message.log_time))
        assert prefix == ours
