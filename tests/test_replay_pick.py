"""biggrasp replay of pick records: the attempts as typed objects, their pose samples, one animation per
attempt, the folded timeline, and re-running every recorded attempt from the record alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_server import ok

from biggrasp.record.pick_replay import pick_rounds
from biggrasp.record.replay import open_replay

PICK = ["--gripper", "chameleon_dhef", "--planner", "centroid", "--objects", "builtin", "--layout", "isolated",
        "--rounds", "1", "--objects-per-round", "3", "--seed", "3"]


@pytest.fixture(scope="module")
def picked(tmp_path_factory, server) -> Path:
    """A short real pick run: one pile of 3 built-in objects, the chameleon with the centroid planner."""
    out = tmp_path_factory.mktemp("pick") / "run"
    ok(server, "pick", *PICK, "--out", out)
    return out


def _gif_frames(path: Path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as image:
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(image)]


def _rewrite(source: Path, target: Path, change) -> None:
    """Copy a record message by message with the mcap writer, `change(topic, payload dict)` editing JSON
    payloads (returns the new dict, or None to keep it)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(source, "rb") as f:
        reader = make_reader(f)
        library = reader.get_header().library
        items = list(reader.iter_messages())
    with open(target, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(library=library)
        schemas, channels = {}, {}
        for schema, channel, message in items:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata)
            data = message.data
            if channel.message_encoding == "json":
                edited = change(channel.topic, json.loads(data))
                if edited is not None:
                    data = json.dumps(edited).encode()
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        writer.finish()


# ---------------------------------------------------------------------------------------------- the record


def test_every_attempt_reads_back_with_its_view_grasp_poses_and_outcome(picked):
    saved = json.loads((picked / "pick.json").read_text())["rounds"]
    piles = list(pick_rounds(open_replay(picked / "pick.mcap")))
    assert [p.round for p in piles] == [0] and piles[0].seed == 3 and piles[0].gripper == "chameleon_dhef"
    pile = piles[0]
    assert sorted(pile.objects) == sorted(o["id"] for o in pile.document["objects"]) and len(pile.objects) == 3
    recorded = saved[0]["attempts"]
    assert [a.outcome["reason"] for a in pile.attempts] == [a["reason"] for a in recorded]
    for attempt, saved_attempt in zip(pile.attempts, recorded):
        assert attempt.depth.shape == (240, 240) and attempt.depth.dtype == np.float32
        np.testing.assert_allclose(attempt.grasp_T[:3, 3], saved_attempt["grasp"]["point_m"], atol=1e-12)
        assert [s.stage for s in attempt.states] == [s["stage"] for s in saved_attempt["states"]]
        for state, saved_state in zip(attempt.states, saved_attempt["states"]):  # joint angles exactly as simulated (JSON)
            assert state.time_s == saved_state["time_s"] and state.q.tolist() == saved_state["q"]
            assert sorted(state.objects) == sorted(int(k) for k in saved_state["objects"])


def test_pose_samples_fall_every_sample_interval_from_the_home_posture(picked):
    from biggrasp.sim.pick import PickConfig
    from biggrasp.sim.world import SimConfig

    config = PickConfig()
    dt = SimConfig().physics.timestep_s
    every = round(config.sample_s / dt)
    pile = next(pick_rounds(open_replay(picked / "pick.mcap")))
    for attempt in pile.attempts:
        steps = round(attempt.outcome["sim_time_s"] / dt)
        samples = attempt.samples
        # at the start, before every step k > 0 with k % every == 0, and at the end
        assert len(samples) == 2 + (steps - 1) // every
        times = [s.time_s for s in samples]
        assert times[:-1] == pytest.approx([k * every * dt for k in range(len(samples) - 1)], abs=1e-12)
        assert times[-1] == pytest.approx(attempt.outcome["sim_time_s"], abs=1e-9)
        first = samples[0]
        assert first.stage == "start" and samples[-1].stage == "end"
        assert {f"iiwa_link_{k}" for k in range(8)} | {"iiwa_link_flange", "tool_tcp"} <= set(first.links)
        # the arm starts at its home posture: the TCP at PickConfig.home_tcp_m, tool pointing down
        np.testing.assert_allclose(first.links["tool_tcp"][:3, 3], config.home_tcp_m, atol=1e-3)
        assert first.links["tool_tcp"][2, 2] == pytest.approx(-1.0, abs=1e-3)
        np.testing.assert_allclose(first.links["iiwa_link_0"][:3, 3], config.placement.base_T()[:3, 3], atol=1e-6)
        if attempt.outcome["success"]:  # the lifted object rises by the lift height while held
            oid = attempt.outcome["removed_id"]
            held = [s for s in samples if s.stage == "hold" and oid in s.objects]
            assert held and held[-1].objects[oid][2, 3] - first.objects[oid][2, 3] == pytest.approx(0.1, abs=0.02)
            assert oid not in samples[-1].objects  # removed from the pile at the end


def test_timeline_folds_poses_and_names_every_attempt(server, picked):
    reply = ok(server, "replay", picked / "pick.mcap", "--json", "--rows", "0")
    rows = json.loads(reply["stdout"])["timeline"]
    pile = next(pick_rounds(open_replay(picked / "pick.mcap")))
    attempts = [r for r in rows if r["topic"] == "/pick/attempt"]
    assert [r["text"].split(": ", 1)[1].split(" - ")[0] for r in attempts] == [a.outcome["reason"] for a in pile.attempts]
    assert attempts[0]["text"].startswith("chameleon_dhef / centroid round 0 attempt 0: ")
    poses = [r for r in rows if r["kind"] == "poses"]
    counted = sum(r["data"]["messages"].get("/pick/joint_states", 0) for r in poses)
    assert counted == sum(len(a.states) + len(a.samples) for a in pile.attempts)
    assert len(rows) < 10 * len(pile.attempts)  # dozens of pose messages per attempt make a few rows
    assert any(r["topic"] == "/pick/round" and "ended:" in r["text"] for r in rows)


# ---------------------------------------------------------------------------------------------- animation


def test_export_draws_one_gif_per_attempt_with_a_frame_per_pose_sample(server, picked, tmp_path):
    out = tmp_path / "export"
    ok(server, "replay", picked / "pick.mcap", "--export", out)
    pile = next(pick_rounds(open_replay(picked / "pick.mcap")))
    index = json.loads((out / "index.json").read_text())
    entries = index["animations"]
    assert [(e["round"], e["attempt"], e["reason"]) for e in entries] == [(0, a.attempt, a.outcome["reason"]) for a in pile.attempts]
    for entry, attempt in zip(entries, pile.attempts):
        frames = _gif_frames(out / entry["file"])
        assert len(frames) == entry["frames"] == len(attempt.samples)
        assert frames[0].shape == (320, 640, 3)
        assert all(not np.array_equal(a, b) for a, b in zip(frames, frames[1:]))  # every frame is a new moment
        # the arm moves: the views (without the caption's rows) change between the start and the middle
        body = slice(40, 290)
        changed = np.any(frames[0][body] != frames[len(frames) // 2][body], axis=-1).sum()
        assert changed > 200
    assert not any("animation" in n for n in index["notes"])


def test_the_contact_sheet_of_a_pick_record_lays_its_views_out_in_rows(server, picked, tmp_path):
    """One camera view an attempt: the sheet wraps them into rows of SHEET_COLUMNS, not one column of steps."""
    from matplotlib.image import imread

    from biggrasp.record.export import SHEET_COLUMNS

    out = tmp_path / "export"
    ok(server, "replay", picked / "pick.mcap", "--export", out)
    views = [e for e in json.loads((out / "index.json").read_text())["pictures"] if e["topic"] == "/camera/depth"]
    assert len(views) >= 2
    cols, rows = min(len(views), SHEET_COLUMNS), -(-len(views) // SHEET_COLUMNS)
    height, width = imread(out / "contact_sheet.png").shape[:2]
    assert abs(width - 1.9 * cols * 80) <= 1 and abs(height - (2.05 * rows + 0.4) * 80) <= 1, (width, height, len(views))


def test_animation_of_a_record_without_pose_samples_shows_the_stage_ends(tmp_path):
    """Records written before pose samples were recorded still animate (objects only, one frame per stage end)."""
    from biggrasp.cli.pick import run_cell
    from biggrasp.record import Recorder
    from biggrasp.record.export import export_pictures
    from biggrasp.sim.benchmark import PickBenchmarkConfig

    config = PickBenchmarkConfig(gripper="suction", planner="centroid", objects="builtin", layout="isolated", rounds=1, objects_per_round=1,
                                 seed=3, max_attempts=1, sample_s=None)
    path = tmp_path / "old.mcap"
    with Recorder(path, command="pick", config=config.model_dump(mode="json"), seed=3, argv=["biggrasp", "pick"]) as rec:
        rounds, _ = run_cell(config, 1, rec)
    attempt = next(pick_rounds(open_replay(path))).attempts[0]
    assert attempt.samples == [] and len(attempt.states) == len(rounds[0]["attempts"][0]["states"]) >= 2
    result = export_pictures(open_replay(path), tmp_path / "export")
    assert len(result.animations) == 1 and len(_gif_frames(result.animations[0])) == len(attempt.states)
    assert any("no robot link poses" in n for n in result.notes)


# ---------------------------------------------------------------------------------------------- re-simulation


def test_resimulate_reruns_every_attempt_identically(server, picked):
    reply = ok(server, "replay", picked / "pick.mcap", "--resimulate", "--json")
    result = json.loads(reply["stdout"])["resimulate"]
    pile = next(pick_rounds(open_replay(picked / "pick.mcap")))
    assert result["identical"], [s for s in result["steps"] if not s["identical"]]
    assert [s["what"] for s in result["steps"]] == ["chameleon_dhef / centroid round 0 (seed 3): pile"] + [
        f"chameleon_dhef / centroid round 0 (seed 3) attempt {a.attempt}" for a in pile.attempts]
    names = [o["name"] for o in result["steps"][1]["outputs"]]
    assert names == ["planner's view (depth)", "planner's grasp", "labelled pixels", "grasps turned down by the motion planner", "outcome (success)",
                     "reason", "lifted object", "outcome details", "arm and objects at stage ends", "pose samples"]
    assert [o["name"] for o in result["steps"][0]["outputs"]] == ["pile from config and seed", "how the round ended", "grasps turned down at the round's end"]


def test_grasps_turned_down_by_the_motion_planner_are_recorded_and_rerun(server, tmp_path):
    """The suction oracle on the demo's pile: the pyramid's flat faces, its best grasps, are out of the arm's
    reach; they are turned down (not attempted), recorded, and the re-run turns down the same ones."""
    out = tmp_path / "turned"
    ok(server, "pick", "--gripper", "suction", "--planner", "oracle", "--objects", "builtin", "--layout", "stacked",
       "--rounds", "1", "--objects-per-round", "4", "--seed", "0", "--out", out)
    saved = json.loads((out / "pick.json").read_text())
    record = saved["rounds"][0]
    turned = [r for a in record["attempts"] for r in a["rejected"]] + record["rejected_at_end"]
    assert turned and all(r["reason"] == "unreachable" and r["grasp"]["object_id"] for r in turned)
    assert "unreachable" not in [a["reason"] for a in record["attempts"]]
    assert saved["summary"]["rejected"] == {"unreachable": len(turned)}
    pile = next(pick_rounds(open_replay(out / "pick.mcap")))
    assert [a.outcome["rejected"] for a in pile.attempts] == [a["rejected"] for a in record["attempts"]]
    assert pile.data["rejected_at_end"] == record["rejected_at_end"]
    reply = ok(server, "replay", out / "pick.mcap", "--resimulate", "--json")
    assert json.loads(reply["stdout"])["resimulate"]["identical"]
    # --replans 0: every chosen grasp attempted, as rounds ran before; the pyramid's grasps fail as attempts
    every = tmp_path / "every"
    ok(server, "pick", "--gripper", "suction", "--planner", "oracle", "--objects", "builtin", "--layout", "stacked",
       "--rounds", "1", "--objects-per-round", "4", "--seed", "0", "--replans", "0", "--out", every)
    saved = json.loads((every / "pick.json").read_text())
    attempts = saved["rounds"][0]["attempts"]
    assert saved["config"]["replans"] == 0 and "unreachable" in [a["reason"] for a in attempts]
    assert all(a["rejected"] == [] for a in attempts) and saved["rounds"][0]["rejected_at_end"] == [] and saved["summary"]["rejected"] == {}
    reply = ok(server, "replay", every / "pick.mcap", "--resimulate", "--json")
    assert json.loads(reply["stdout"])["resimulate"]["identical"]


def test_resimulate_reports_a_tampered_record_as_different(server, picked, tmp_path):
    source = picked / "pick.mcap"
    pile = next(pick_rounds(open_replay(source)))
    first = pile.attempts[0].outcome

    def outcome_changed(topic, data):  # the first attempt's recorded reason and lifted object changed
        if topic == "/pick/attempt" and data["attempt"] == 0:
            return {**data, "reason": "slipped" if first["reason"] != "slipped" else "success", "removed_id": first["removed_id"] + 7}
        return None

    changed = tmp_path / "outcome.mcap"
    _rewrite(source, changed, outcome_changed)
    reply = server.run(["replay", str(changed), "--resimulate", "--json"])
    assert reply["code"] == 1, reply["stderr"][-2000:]
    steps = json.loads(reply["stdout"])["resimulate"]["steps"]
    differ = {(s["what"], o["name"]) for s in steps for o in s["outputs"] if not o["identical"]}
    assert differ == {("chameleon_dhef / centroid round 0 (seed 3) attempt 0", "reason"),
                      ("chameleon_dhef / centroid round 0 (seed 3) attempt 0", "lifted object")}

    def grasp_broken(topic, data):  # an approach axis of zeros cannot be attempted
        if topic == "/pick/attempt" and data["attempt"] == 0:
            return {**data, "grasp": {**data["grasp"], "approach": [0.0, 0.0, 0.0]}}
        return None

    broken = tmp_path / "grasp.mcap"
    _rewrite(source, broken, grasp_broken)
    reply = server.run(["replay", str(broken), "--resimulate"])
    assert reply["code"] == 1 and "Traceback" not in reply["stderr"] and "re-run steps differ" in reply["stderr"]
    from biggrasp.record.resimulate import resimulate

    checks = resimulate(open_replay(broken))
    by_what = {c.what: c for c in checks}
    attempt0 = by_what["chameleon_dhef / centroid round 0 (seed 3) attempt 0"]
    assert [c.name for c in attempt0.comparisons if not c.identical] == ["planner's grasp", "attempt"]
    assert "cannot be attempted" in attempt0.comparisons[-1].detail
    later = [c for c in checks if c.what.startswith("chameleon_dhef / centroid round 0 (seed 3) attempt ") and not c.what.endswith(" attempt 0")]
    assert len(later) == len(pile.attempts) - 1 and all(c.comparisons[0].detail.startswith("not re-run") for c in later)

    def pile_moved(topic, data):  # the recorded pile's first object moved 5 mm along x
        if topic == "/scene/document":
            objects = [dict(o) for o in data["objects"]]
            pose = [list(row) for row in objects[0]["pose"]]
            pose[0][3] += 0.005
            objects[0]["pose"] = pose
            return {**data, "objects": objects}
        return None

    moved = tmp_path / "pile.mcap"
    _rewrite(source, moved, pile_moved)
    checks = resimulate(open_replay(moved))
    assert not checks[0].comparisons[0].identical and checks[0].comparisons[0].name == "pile from config and seed"
    assert not all(c.identical for c in checks[1:])  # the views of the moved pile differ from the recorded ones


def test_pose_transforms_agree_with_frame_transforms_and_refuse_non_unit_quaternions(tmp_path):
    from scipy.spatial.transform import Rotation

    from biggrasp.errors import RecordError
    from biggrasp.record import Recorder, RunRecord
    from biggrasp.record.foxglove import frame_transforms, pose_transforms, transform_to_matrix

    rng = np.random.default_rng(4)
    quats = Rotation.random(6, random_state=5).as_quat()  # x y z w
    positions = rng.uniform(-1, 1, (6, 3))
    names = [f"f{k}" for k in range(6)]
    fast = pose_transforms("world", names, np.hstack([positions, quats]), time_ns=1_500_000_001)
    Ts = []
    for p, q in zip(positions, quats):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_quat(q).as_matrix(), p
        Ts.append(T)
    slow = frame_transforms([("world", n, T) for n, T in zip(names, Ts)], time_ns=1_500_000_001)
    for a, b, T in zip(fast.transforms, slow.transforms, Ts):
        assert (a.child_frame_id, a.parent_frame_id, a.timestamp.seconds, a.timestamp.nanos) == (b.child_frame_id, "world", 1, 500_000_001)
        np.testing.assert_allclose(transform_to_matrix(a), T, atol=1e-12)
        np.testing.assert_allclose(transform_to_matrix(b), T, atol=1e-12)
    bad = np.hstack([positions, 1.01 * quats])
    with pytest.raises(RecordError, match=r"poses\[0\] \(world -> f0\): expected a unit quaternion"):
        pose_transforms("world", names, bad, time_ns=0)
    with pytest.raises(RecordError, match="poses"):
        pose_transforms("world", names, np.zeros((5, 7)), time_ns=0)
    path = tmp_path / "poses.mcap"  # through the recorder and back
    with Recorder(path, command="test", config={}, seed=0, argv=["test"]) as rec:
        rec.log_poses("/pick/tf", "world", names, np.hstack([positions, quats]), time_ns=7)
    (message,) = list(RunRecord(path).messages(["/pick/tf"]))
    np.testing.assert_allclose(transform_to_matrix(message.data.transforms[3]), Ts[3], atol=1e-12)


def test_a_compare_pick_record_keeps_its_cells_apart_and_reruns_identically(server, tmp_path):
    """Each cell's simulated timeline starts after the previous cell's, so log-time order keeps cells apart."""
    out = tmp_path / "cmp"
    ok(server, "compare", "--pick", "--grippers", "suction", "--planners", "centroid,random", "--objects", "builtin", "--layout", "isolated",
       "--rounds", "1", "--objects-per-round", "2", "--seed", "2", "--out", out)
    record = out / "compare_pick.mcap"
    piles = list(pick_rounds(open_replay(record)))
    assert [(p.gripper, p.planner) for p in piles] == [("suction", "centroid"), ("suction", "random")]
    assert all([a.attempt for a in p.attempts] == list(range(len(p.attempts))) and p.attempts for p in piles)
    assert max(a.time_ns for a in piles[0].attempts) < min(a.time_ns for a in piles[1].attempts)
    reply = ok(server, "replay", record, "--resimulate", "--json")
    result = json.loads(reply["stdout"])["resimulate"]
    assert result["identical"] and len(result["steps"]) == sum(1 + len(p.attempts) for p in piles)


def test_a_cut_pick_record_replays_its_complete_rounds(server, tmp_path):
    """A pick run killed in its second round: export and re-run cover the first round; the second is not there."""
    out = tmp_path / "two"
    ok(server, "pick", "--gripper", "suction", "--planner", "centroid", "--objects", "builtin", "--layout", "isolated",
       "--rounds", "2", "--objects-per-round", "1", "--seed", "3", "--out", out)
    data = (out / "pick.mcap").read_bytes()
    full = list(pick_rounds(open_replay(out / "pick.mcap")))
    assert len(full) == 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 2000])  # inside the summary or the last chunk: round 0 is complete
    piles = list(pick_rounds(open_replay(cut)))
    assert open_replay(cut).truncated and [p.round for p in piles][:1] == [0]
    assert [a.outcome for a in piles[0].attempts] == [a.outcome for a in full[0].attempts]
    reply = server.run(["replay", str(cut), "--resimulate", "--json", "--export", str(tmp_path / "export")])
    assert reply["code"] == 0, reply["stderr"][-2000:]
    doc = json.loads(reply["stdout"])
    assert doc["resimulate"]["identical"] and doc["warning"].startswith("warning:")
    assert len(doc["export"]["animations"]) == sum(len(p.attempts) for p in piles)
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:4000])  # only the run info
    reply = server.run(["replay", str(head), "--resimulate"])
    assert reply["code"] == 2 and "holds no recorded round to re-run" in reply["stderr"] and "Traceback" not in reply["stderr"]


def test_taking_pose_samples_does_not_change_the_attempt():
    """The same grasp on the same pile, with and without samples: the same outcome and stage ends, bit for bit."""
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.plugin_manager import load_registry
    from biggrasp.sim import Grasp, PickConfig, pick_once
    from biggrasp.sim.pick import _json_ready
    from biggrasp.sim.scenes import builtin_objects_scene

    scene, objects = builtin_objects_scene([("can", (0.0, 0.0))])  # as docs/picking.md picks it: a success
    parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    chameleon = load_registry().gripper("chameleon_dhef")
    grasp = Grasp(point=np.array([0.0, 0.0, 0.1]), approach=np.array([0.0, 0.0, 1.0]), depth_m=0.0, object_id=1)
    results = [pick_once(scene, grasp, chameleon.executor(chameleon.spec_model()), parts, PickConfig(sample_s=s)) for s in (None, 0.2)]
    plain, sampled = ({k: v for k, v in _json_ready(r.summary()).items() if k != "timings"} for r in results)
    assert plain == sampled and plain["reason"] == "success"
    assert _json_ready(results[0].states) == _json_ready(results[1].states)
    assert results[0].samples == [] and len(results[1].samples) > 10
