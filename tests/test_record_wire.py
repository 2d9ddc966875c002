"""biggrasp.record.wire: foxglove.RawImage read from its wire bytes, against protobuf's own parser."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from biggrasp.record import Recorder, RunRecord, foxglove, image_to_array
from biggrasp.record.reader import RecordedImage
from biggrasp.record.wire import WireError, raw_image_view


def _images(rng):
    h, w = 7, 5
    return [
        foxglove.depth_image(rng.random((h, w), dtype=np.float32), frame_id="camera", time_ns=1_700_000_000_123_456_789),
        foxglove.mask_image(rng.random((h, w)) > 0.5, frame_id="cam/é", time_ns=5),
        foxglove.ids_image(rng.integers(0, 65535, (h, w)), frame_id="camera", time_ns=0),
        foxglove.rgb_image(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), frame_id="", time_ns=2**40),
        RawImage(),  # every field at its default: protobuf writes nothing
        RawImage(width=300, height=2, step=1200, encoding="32FC1", data=rng.random((2, 300), dtype=np.float32).tobytes()),
    ]


def test_raw_image_view_reads_what_protobuf_reads():
    rng = np.random.default_rng(0)
    for message in _images(rng):
        wire = message.SerializeToString()
        view = raw_image_view(memoryview(wire))
        parsed = RawImage.FromString(wire)
        assert (view.frame_id, view.width, view.height, view.encoding, view.step) == (
            parsed.frame_id, parsed.width, parsed.height, parsed.encoding, parsed.step)
        assert bytes(view.data) == parsed.data
        if parsed.encoding:
            a, b = image_to_array(view), image_to_array(parsed)
            assert a.dtype == b.dtype and np.array_equal(a, b) and a.flags.writeable and a.flags.aligned


def test_raw_image_view_skips_fields_it_does_not_read_and_keeps_the_last_of_a_number():
    body = RawImage(width=3, height=1, step=3, encoding="mono8", data=b"abc").SerializeToString()
    unknown = bytes([(15 << 3) | 0, 0x96, 0x01]) + bytes([(14 << 3) | 1]) + b"\x00" * 8  # a varint and a fixed64 field
    again = RawImage(width=4).SerializeToString()
    view = raw_image_view(body + unknown + again)
    assert (view.width, view.height, view.encoding, bytes(view.data)) == (4, 1, "mono8", b"abc")
    assert RawImage.FromString(body + unknown + again).width == 4


@pytest.mark.parametrize("cut", [1, 5, 11, 20])
def test_a_message_cut_short_raises_wire_error(cut):
    wire = foxglove.depth_image(np.ones((4, 4), np.float32), frame_id="camera", time_ns=1).SerializeToString()
    with pytest.raises(WireError):
        raw_image_view(wire[: len(wire) - cut])


def test_a_field_of_the_wrong_wire_type_raises_wire_error():
    with pytest.raises(WireError, match="RawImage.width"):
        raw_image_view(bytes([(2 << 3) | 2, 1, 0]))  # width as a length-delimited field
    with pytest.raises(WireError, match="groups"):
        raw_image_view(bytes([(2 << 3) | 3]))


def test_run_record_image_arrays_equal_the_protobuf_path(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "images.mcap"
    with Recorder(path, command="test", config={}, seed=0, argv=["test"], chunk_size=4096) as rec:
        for t in range(30):
            rec.log_depth("/d", rng.random((17, 13), dtype=np.float32), frame_id="camera", time_ns=10 + t)
            rec.log_mask("/m", rng.random((17, 13)) > 0.3, frame_id="camera", time_ns=10 + t)
            rec.log_ids("/i", rng.integers(0, 9, (17, 13)), frame_id="camera", time_ns=10 + t)
            rec.log_json("/j", {"t": t}, time_ns=10 + t)
    record = RunRecord(path)
    plain = list(record.messages())
    arrays = list(record.messages(image_arrays=True))
    assert [(m.topic, m.log_time_ns) for m in plain] == [(m.topic, m.log_time_ns) for m in arrays]
    images = 0
    for p, a in zip(plain, arrays):
        if p.schema_name == "foxglove.RawImage":
            images += 1
            assert isinstance(a.data, RecordedImage) and (a.data.frame_id, a.data.encoding) == (p.data.frame_id, p.data.encoding)
            expected = image_to_array(p.data)
            assert a.data.array.dtype == expected.dtype and np.array_equal(a.data.array, expected)
        else:
            assert a.data == p.data
    assert images == 90


def _primitives(rng):
    from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

    from biggrasp.record.foxglove import MeshEntity, scene_update

    vertices = rng.normal(size=(50, 3))
    vertices[rng.random((50, 3)) < 0.2] = 0.0  # zero coordinates are left out of the wire bytes
    vertices[7] = 0.0  # a point of no coordinate at all: an empty entry
    faces = rng.integers(0, 50, (30, 3))
    update = scene_update([MeshEntity(id=f"object_{k}", vertices=vertices * (k + 1), faces=faces, pose=np.eye(4),
                                      metadata={"name": "x"}) for k in range(3)], frame_id="world", time_ns=1)
    primitives = [t for e in update.entities for t in e.triangles]
    return primitives + [TriangleListPrimitive()]  # and one without points


def test_triangle_points_equal_protobufs_points():
    from biggrasp.record.wire import triangle_points

    primitives = _primitives(np.random.default_rng(2))
    got = triangle_points(primitives)
    assert len(got) == len(primitives)
    for primitive, points in zip(primitives, got):
        expected = np.array([(p.x, p.y, p.z) for p in primitive.points], dtype=np.float64).reshape(-1, 3)
        assert points.shape == expected.shape and points.dtype == np.float64 and np.array_equal(points, expected)
    assert got[0].shape == (50, 3) and (got[0] == 0).any() and not got[-1].size


def test_triangle_points_of_points_protobuf_writes_otherwise_come_from_protobuf():
    """Points the wire path does not read (a coordinate written twice, out of field order or with an unknown
    field) still give protobuf's values."""
    from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

    from biggrasp.record.wire import triangle_points

    def point(*fields):  # a Point3 entry of the given (field number, value) pairs, in this order
        body = b"".join(bytes([(n << 3) | 1]) + np.float64(v).tobytes() for n, v in fields)
        return bytes([(2 << 3) | 2, len(body)]) + body

    for entries in ([point((1, 1.0), (1, 2.0))], [point((2, 5.0), (1, 3.0))], [point((1, 1.0)), point((4, 9.0))]):
        wire = b"".join(entries)
        primitive = TriangleListPrimitive.FromString(wire)
        expected = np.array([(p.x, p.y, p.z) for p in primitive.points], dtype=np.float64).reshape(-1, 3)
        assert np.array_equal(triangle_points([primitive])[0], expected)
