"""biggrasp replay: the summary and timeline of real records, truncated records, bad inputs, the typed steps
and the exported pictures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_server import ok

from biggrasp.record.replay import EventStep, LabelStep, SceneStep, open_replay

TINY = "clutter: {min_objects: 2, max_objects: 4}\ncamera: {width_px: 48, height_px: 48}\n"
DEMO_GRIPPERS = "jaw,suction,chameleon_dhef"


@pytest.fixture(scope="module")
def records(tmp_path_factory, server) -> Path:
    """Records of scene, render, label (jaw and chameleon) and a two-scene demo on small built-in scenes."""
    d = tmp_path_factory.mktemp("records")
    (d / "tiny.yaml").write_text(TINY)
    ok(server, "scene", "--out", d / "scene.json", "--seed", "3", "--settle", "none", "--config", d / "tiny.yaml")
    ok(server, "render", d / "scene.json", "--out", d / "view.npz")
    ok(server, "label", d / "scene.json", "--gripper", "jaw", "--out", d / "jaw.npz")
    ok(server, "label", d / "scene.json", "--gripper", "chameleon_dhef", "--out", d / "cham.npz")
    ok(server, "demo", "--out", d / "demo", "--scenes", "2", "--seed", "4", "--config", d / "tiny.yaml", "--settle", "none",
       "--grippers", DEMO_GRIPPERS)
    return d


def replay_json(server, path: Path, *extra: str) -> tuple[dict, dict]:
    reply = server.run(["replay", str(path), "--json", *extra])
    assert reply is not None
    return reply, (json.loads(reply["stdout"]) if reply["code"] == 0 else {})


# ---------------------------------------------------------------------------------------------- summary


def test_summary_says_what_the_demo_was(server, records):
    reply, doc = replay_json(server, records / "demo" / "demo.mcap")
    s = doc["summary"]
    assert s["command"] == "demo" and s["seed"] == 4 and s["status"] == "ok" and not s["truncated"]
    assert s["argv"] and all(isinstance(a, str) for a in s["argv"])  # sys.argv of the process (here the test's CLI server)
    assert set(s["config"]["grippers"]) == set(DEMO_GRIPPERS.split(","))
    assert s["versions"]["biggrasp"] and s["versions"]["numpy"] == np.__version__
    assert s["duration_s"] > 0 and s["writer"].startswith("biggrasp/")
    assert doc["complete"] and doc["warning"] is None and reply["stderr"] == ""
    kinds = [row["kind"] for row in doc["timeline"]]
    topics = [row["topic"] for row in doc["timeline"]]
    assert topics[0] == "/run/info" and topics[-1] == "/run/end"
    assert kinds.count("scene") == 2 and kinds.count("labels") == 2 * 3
    done = [row["text"] for row in doc["timeline"] if row["topic"] == "/events"]
    assert done == ["scene done: scene=scene_00004 seed=4 objects=" + done[0].rsplit("=", 1)[1],
                    "scene done: scene=scene_00005 seed=5 objects=" + done[1].rsplit("=", 1)[1]]
    times = [row["t_s"] for row in doc["timeline"]]
    assert times == sorted(times) and times[0] == 0.0
    assert abs(times[-1] - s["duration_s"]) < 1.0


def test_table_output_names_the_command_and_every_step(server, records):
    reply = ok(server, "replay", records / "jaw.mcap")
    text = reply["stdout"]
    for words in ("command", "label", "status", "ok", "/run/info", "/camera", "labels jaw", "/labels/stats", "labelled", "/run/end"):
        assert words in text, words


def test_rows_limits_the_timeline_and_says_so(server, records):
    reply = ok(server, "replay", records / "demo" / "demo.mcap", "--rows", "3")
    assert "the first 3 of" in reply["stdout"] and "/run/end" not in reply["stdout"]


def test_unknown_json_topics_are_shown_by_name_and_fields(tmp_path):
    from biggrasp.record import Recorder
    from biggrasp.record.timeline import timeline

    path = tmp_path / "new.mcap"
    with Recorder(path, command="pick", config={}, seed=1, argv=["biggrasp", "pick"]) as rec:
        rec.log_json("/pick/outcome", {"attempt": 3, "success": False, "reason": "slipped", "force_n": 1.25})
    rows = list(timeline(open_replay(path)))
    assert [r.topic for r in rows] == ["/run/info", "/pick/outcome", "/run/end"]
    assert rows[1].kind == "event" and rows[1].text == "attempt=3 success=False reason=slipped force_n=1.25"
    assert rows[1].data == {"attempt": 3, "success": False, "reason": "slipped", "force_n": 1.25}


# ---------------------------------------------------------------------------------------------- robustness


def test_a_record_cut_at_any_byte_replays_its_prefix_with_one_warning(server, records, tmp_path):
    """The demo's record cut at every 1/60 of its length and near its start: once its first chunk is whole, exit
    0, one warning line, and a timeline that is the full one's, up to a last step that may lack the images after
    the cut; before that, refused in one line as a record with no complete message."""
    full_path = records / "demo" / "demo.mcap"
    data = full_path.read_bytes()
    _, full = replay_json(server, full_path)
    expected = [(r["topic"], r["text"]) for r in full["timeline"]]
    offsets = sorted({1, 5, 8, 9, 30, 100, *range(200, len(data), max(1, len(data) // 60)), len(data) - 1})
    previous = -1
    seen_partial = 0
    refused = []
    for cut in offsets:
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(data[:cut])
        reply, doc = replay_json(server, path)
        if reply["code"] == 2 and previous < 0:  # no chunk complete yet
            lines = reply["stderr"].splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"error: {path}: a run record with no complete message ({cut} bytes"), reply["stderr"]
            refused.append(cut)
            path.unlink()
            continue
        assert reply["code"] == 0, f"cut at {cut}: {reply['stderr']}"
        warnings = [line for line in reply["stderr"].splitlines() if line.startswith("warning:")]
        assert len(warnings) == 1 and len(reply["stderr"].splitlines()) == 1, f"cut at {cut}: {reply['stderr']}"
        assert f"cut short at byte {cut}" in warnings[0]
        got = [(r["topic"], r["text"]) for r in doc["timeline"]]
        assert got[:-1] == expected[: max(len(got) - 1, 0)], f"cut at {cut}"
        if got:
            assert got[-1][0] == expected[len(got) - 1][0]
        ended = bool(got) and got[-1][0] == "/run/end"  # a cut in the summary section after /run/end
        assert doc["summary"]["truncated"] and doc["summary"]["status"] == ("ok" if ended else "unfinished")
        messages = doc["summary"]["messages"]
        assert messages >= max(previous, 1), f"cut at {cut}: {messages} messages, {previous} at the cut before"
        previous = messages
        seen_partial += 0 < len(got) < len(expected)
        path.unlink()
    assert previous >= full["summary"]["messages"] - 1  # the cut before the last byte loses only /run/end at most
    assert seen_partial >= 20
    assert refused[:4] == [1, 5, 8, 9] and len(refused) < len(offsets) // 4


def test_a_record_damaged_in_the_middle_replays_up_to_the_damage(server, records, tmp_path):
    data = bytearray((records / "demo" / "demo.mcap").read_bytes())
    data[len(data) // 2] ^= 0xFF
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    reply, doc = replay_json(server, path)
    assert reply["code"] == 0 and reply["stderr"].startswith("warning:") and "damaged" in reply["stderr"]
    assert len(reply["stderr"].splitlines()) == 1
    assert 1 <= len(doc["timeline"]) and not doc["complete"]


def other_program_mcap(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="some-robot-logger 2.0")
        schema = writer.register_schema(name="Ping", encoding="jsonschema", data=b'{"type": "object"}')
        channel = writer.register_channel(topic="/ping", message_encoding="json", schema_id=schema)
        writer.add_message(channel, log_time=1, publish_time=1, data=b'{"n": 1}')
        writer.finish()


def cut_in_first_chunk(path: Path) -> None:
    """A real record cut one byte before the end of its first chunk: its header whole, no message complete."""
    from biggrasp.record import Recorder
    from biggrasp.record.reader import MAGIC

    whole = path.with_name("whole.mcap")
    with Recorder(whole, command="scene", config={}, seed=1, argv=["biggrasp", "scene"]) as rec:
        rec.log_event("first")
        rec.flush()
        rec.log_event("second")
    data = whole.read_bytes()
    at = len(MAGIC)
    while data[at] != 0x06:  # opcode 6: Chunk
        at += 9 + int.from_bytes(data[at + 1 : at + 9], "little")
    path.write_bytes(data[: at + 9 + int.from_bytes(data[at + 1 : at + 9], "little") - 1])


def _chunks_of_a_record(path: Path) -> tuple[bytearray, list[tuple[int, int]]]:
    """A real record of four chunks (a flush after each event) written at `path`, and (offset, record length)
    of each chunk, in file order."""
    from biggrasp.record import Recorder
    from biggrasp.record.reader import MAGIC

    with Recorder(path, command="scene", config={}, seed=1, argv=["biggrasp", "scene"]) as rec:
        for k in range(4):
            rec.log_event(f"event {k}")
            rec.flush()
    data = bytearray(path.read_bytes())
    chunks, at = [], len(MAGIC)
    while data[at] != 0x02:  # opcode 2: Footer
        length = int.from_bytes(data[at + 1 : at + 9], "little")
        if data[at] == 0x06:  # opcode 6: Chunk
            chunks.append((at, length))
        at += 9 + length
    assert len(chunks) >= 4
    return data, chunks


CHUNK_SIZE_FIELD = 9 + 8 + 8  # opcode, length, message start and end times; then the uncompressed size (8 bytes)


@pytest.mark.parametrize("where, reason", [("middle", "CRC mismatch (the chunk was changed after it was written)"),
                                           # a size of terabytes, or past an index: checked before a buffer is taken
                                           (CHUNK_SIZE_FIELD + 5, "its zstd frame holds"), (CHUNK_SIZE_FIELD + 7, "its zstd frame holds")],
                         ids=["records", "size", "size-top-byte"])
@pytest.mark.parametrize("cut", [False, True], ids=["complete", "cut"])
@pytest.mark.parametrize("as_json", [False, True], ids=["table", "json"])
def test_a_record_whose_first_chunk_is_damaged_is_refused_in_one_line_naming_it(server, tmp_path, where, reason, cut, as_json):
    """Bytes flipped inside the first chunk (the later ones intact), of a complete record or one cut inside its
    last chunk: not "no /run/info" nor "stopped before its first chunk was written", but that chunk, unreadable."""
    path = tmp_path / "run.mcap"
    data, chunks = _chunks_of_a_record(path)
    start, length = chunks[0]
    for k in range(length // 2, length // 2 + 8) if where == "middle" else [where]:
        data[start + k] ^= 0xFF
    path.write_bytes(bytes(data[: chunks[-1][0] + 5] if cut else data))
    reply = server.run(["replay", str(path), *(["--json"] if as_json else [])])
    lines = reply["stderr"].splitlines()
    assert reply["code"] == 2 and len(lines) == 1 and reply["stdout"] == "", reply["stderr"]
    assert lines[0].startswith(f"error: {path}: its first chunk cannot be read (chunk at {start}: {reason}"), lines[0]
    assert "so the record holds no complete message" in lines[0] and "nothing to replay" in lines[0]


@pytest.mark.parametrize("cut", [False, True], ids=["complete", "cut"])
def test_a_record_damaged_after_its_first_chunk_replays_that_chunk_with_one_warning(server, tmp_path, cut):
    path = tmp_path / "run.mcap"
    data, chunks = _chunks_of_a_record(path)
    start, length = chunks[1]
    for k in range(length // 2, length // 2 + 8):
        data[start + k] ^= 0xFF
    path.write_bytes(bytes(data[: chunks[-1][0] + 5] if cut else data))
    reply, doc = replay_json(server, path)
    lines = reply["stderr"].splitlines()
    assert reply["code"] == 0 and len(lines) == 1 and lines[0].startswith("warning:"), reply["stderr"]
    assert (f"cut short at byte {chunks[-1][0] + 5}" if cut else f"damaged after 1 messages (chunk at {start}: CRC mismatch") in lines[0]
    assert [row["topic"] for row in doc["timeline"]] == ["/run/info"] and not doc["complete"]


@pytest.mark.parametrize(
    "make, text",
    [
        (lambda p: p.write_bytes(b""), "is empty (0 bytes)"),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n"), "a run record with no complete message (8 bytes, only the MCAP magic)"),
        (lambda p: p.write_bytes(b"\x89MCA"), "a run record with no complete message (4 bytes, cut inside the MCAP magic)"),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n\x01\x20\x00"), "a run record with no complete message (11 bytes, cut inside its MCAP header)"),
        (cut_in_first_chunk, "bytes, no whole, readable chunk after its header); nothing to replay"),
        (lambda p: p.write_text("just some notes\n"), "is not an MCAP file"),
        (lambda p: p.mkdir(), "is a folder"),
        (other_program_mcap, "written by 'some-robot-logger 2.0', not a biggrasp run record"),
        (lambda p: None, "no such run record"),
    ],
    ids=["empty", "magic-only", "cut-in-magic", "cut-in-header", "cut-in-first-chunk", "text", "folder", "other-program", "missing"],
)
@pytest.mark.parametrize("as_json", [False, True], ids=["table", "json"])
def test_bad_inputs_give_one_error_line(server, tmp_path, make, text, as_json):
    path = tmp_path / "run.mcap"
    make(path)
    reply = server.run(["replay", str(path), *(["--json"] if as_json else [])])
    lines = reply["stderr"].splitlines()
    assert reply["code"] == 2 and len(lines) == 1 and lines[0].startswith(f"error: {path}") and text in lines[0], reply["stderr"]
    assert reply["stdout"] == "" and "Traceback" not in reply["stderr"]


def test_a_record_of_a_newer_format_is_refused(tmp_path):
    from biggrasp.errors import RecordError
    from biggrasp.record import recorder as recorder_module

    path = tmp_path / "future.mcap"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(recorder_module, "RECORD_FORMAT_VERSION", 99)
        with recorder_module.Recorder(path, command="scene", config={}, seed=0, argv=[]):
            pass
    with pytest.raises(RecordError, match="record format 99 is newer than this biggrasp reads"):
        open_replay(path)


# ---------------------------------------------------------------------------------------------- typed steps


def test_scene_step_holds_the_rendered_view_bit_for_bit(records):
    from biggrasp.scene import SceneDocument

    steps = [s for s in open_replay(records / "view.mcap").steps() if isinstance(s, SceneStep)]
    assert len(steps) == 1
    step = steps[0]
    with np.load(records / "view.npz") as view:
        assert np.array_equal(step.images["depth"], view["depth"], equal_nan=True)
        assert np.array_equal(step.images["depth_noisy"], view["depth_noisy"], equal_nan=True)
        assert step.images["mask"].dtype == bool and np.array_equal(step.images["mask"], view["mask"])
        assert np.array_equal(step.images["object_ids"], view["object_ids"])
        assert np.allclose(step.K, view["K"]) and np.allclose(step.T_world_camera, view["T_world_camera"], atol=1e-12)
    document = SceneDocument.load(records / "scene.json")
    assert step.scene_document() == document
    assert (step.width, step.height) == (48, 48)
    assert [o.id for o in step.objects] == [f"object_{o.id}" for o in document.objects]
    for recorded, placed in zip(step.objects, document.objects):
        assert np.allclose(recorded.pose, placed.T, atol=1e-12) and recorded.frame_id == "world"
        assert recorded.faces.max() < len(recorded.vertices) and recorded.metadata["name"] == placed.name


def test_label_step_reassembles_the_gripper_maps(records, registry):
    steps = list(open_replay(records / "cham.mcap").steps())
    labels = [s for s in steps if isinstance(s, LabelStep)]
    assert len(labels) == 1 and labels[0].gripper == "chameleon_dhef"
    definition = registry.gripper("chameleon_dhef")
    specs = definition.maps(definition.spec_model())
    maps = labels[0].maps(specs)
    with np.load(records / "cham.npz") as saved:
        assert np.array_equal(labels[0].mask, saved["mask"])
        for name, spec in specs.items():
            assert maps[name].shape == saved[name].shape == spec.shape(48, 48), name
            assert np.array_equal(maps[name], saved[name].astype(np.float32)), name
    events = [s for s in steps if isinstance(s, EventStep)]
    assert [e.topic for e in events] == ["/run/info", "/labels/stats", "/events", "/run/end"]
    assert events[1].data["gripper"] == "chameleon_dhef"


def test_steps_of_a_topic_subset(records):
    run = open_replay(records / "demo" / "demo.mcap")
    steps = list(run.steps(["/camera/depth", "/events"]))
    assert [type(s).__name__ for s in steps] == ["SceneStep", "EventStep", "SceneStep", "EventStep"]
    assert all(set(s.images) == {"depth"} for s in steps if isinstance(s, SceneStep))


# ---------------------------------------------------------------------------------------------- export


def test_export_writes_a_picture_per_image_with_declared_colours(server, records, tmp_path, registry):
    import matplotlib
    from matplotlib.image import imread

    out = tmp_path / "pictures"
    reply = ok(server, "replay", records / "jaw.mcap", "--export", out)
    assert "no pick attempts in this record" in reply["stdout"]
    index = json.loads((out / "index.json").read_text())
    files = {e["topic"]: e for e in index["pictures"]}
    definition = registry.gripper("jaw")
    specs = definition.maps(definition.spec_model())
    drawn = {n for n, s in specs.items() if s.draw != "none"}
    assert {t.rsplit("/", 1)[1] for t in files if t.startswith("/labels/jaw/")} == drawn | {"mask"}
    assert {"/camera/depth", "/camera/mask", "/camera/object_ids"} <= set(files)
    assert (out / "contact_sheet.png").stat().st_size > 5000
    for entry in index["pictures"]:
        assert imread(out / entry["file"]).shape[:2] == (48, 48)
    quality = files["/labels/jaw/quality"]
    lo, hi = specs["quality"].display_range
    assert quality["range"] == [lo, hi] and quality["colormap"] == specs["quality"].cmap and quality["range_from"] == "declared"
    with np.load(records / "jaw.npz") as saved:
        values, mask = saved["quality"], saved["mask"]
    picture = imread(out / quality["file"])[..., :3]
    expected = matplotlib.colormaps[specs["quality"].cmap](np.clip((values - lo) / (hi - lo), 0, 1))[..., :3]
    assert np.abs(picture[mask] - expected[mask]).max() <= 1.5 / 255
    assert np.allclose(picture[~mask], 0.92, atol=1 / 255)


def test_export_without_the_gripper_installed_uses_min_max(records, tmp_path):
    from biggrasp.record.export import export_pictures

    result = export_pictures(open_replay(records / "jaw.mcap"), tmp_path, specs_of=lambda gripper: None)
    index = json.loads(result.index.read_text())
    quality = next(e for e in index["pictures"] if e["topic"] == "/labels/jaw/quality")
    with np.load(records / "jaw.npz") as saved:
        q = saved["quality"][saved["mask"]]
    assert quality["range_from"] == "min..max" and quality["range"] == [float(q.min()), float(q.max())]
    assert any("not installed" in note for note in result.notes)
    assert "no pick attempts in this record: no animation" in result.notes


def test_table_shows_brackets_in_values_as_written(server, tmp_path):
    from biggrasp.record import Recorder

    path = tmp_path / "brackets.mcap"
    with Recorder(path, command="compare", config={"grippers": ["jaw"]}, seed=0, argv=["biggrasp", "compare", "[x]"]) as rec:
        rec.log_event("scene compared", grippers=["jaw"], seconds={"jaw": 0.25})
    reply = ok(server, "replay", path)
    assert "grippers=[jaw] seconds={jaw=0.25}" in reply["stdout"] and "biggrasp compare [x]" in reply["stdout"]


# ---------------------------------------------------------------------------------------------- resimulate


@pytest.mark.parametrize("name, steps", [("scene.mcap", 1), ("view.mcap", 1), ("jaw.mcap", 2), ("cham.mcap", 2), ("demo/demo.mcap", 2 * 4)])
def test_resimulate_reproduces_every_output_bit_for_bit(server, records, name, steps):
    reply = ok(server, "replay", records / name, "--resimulate", "--json")
    result = json.loads(reply["stdout"])["resimulate"]
    assert result["identical"] and len(result["steps"]) == steps
    names = {o["name"] for s in result["steps"] for o in s["outputs"]}
    assert {"mesh vertices", "object poses"} <= names
    if name != "scene.mcap":
        assert {"depth", "mask", "object_ids"} <= names
    if name in ("view.mcap", "demo/demo.mcap"):
        assert "depth_noisy" in names
    if name in ("jaw.mcap", "cham.mcap"):
        assert {"quality", "holds", "label statistics"} <= names
    if name.startswith("scene") or name.startswith("demo"):
        assert "document from config and seed" in names


def test_resimulate_reports_a_changed_pixel(records):
    import dataclasses

    from biggrasp.record.resimulate import resimulate

    run = open_replay(records / "jaw.mcap")
    original = run.steps

    def tampered(topics=None):
        for step in original(topics):
            if isinstance(step, LabelStep):
                quality = step.channels["quality"].copy()
                quality[step.mask.nonzero()[0][0], step.mask.nonzero()[1][0]] += 0.25
                step = dataclasses.replace(step, channels={**step.channels, "quality": quality})
            yield step

    run.steps = tampered
    checks = resimulate(run)
    differ = [(c.what, o.name, o.detail) for c in checks for o in c.comparisons if not o.identical]
    assert differ == [("labels jaw (seed 3)", "quality", "1 of 2304 values differ, largest difference 0.25")]


def test_resimulate_refuses_other_commands(server, tmp_path):
    from biggrasp.record import Recorder

    path = tmp_path / "grasp.mcap"
    with Recorder(path, command="grasp", config={}, seed=None, argv=["biggrasp", "grasp"]):
        pass
    reply = server.run(["replay", str(path), "--resimulate"])
    assert reply["code"] == 2 and "--resimulate re-runs records of scene, render, label, demo" in reply["stderr"]
