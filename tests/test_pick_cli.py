"""``biggrasp pick`` and ``biggrasp compare --pick``: rounds, rates with Wilson intervals, records, same piles."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from biggrasp.sim.benchmark import wilson_interval


def _biggrasp(*args):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=900)


def test_wilson_interval_matches_the_closed_form():
    # 8 of 10: centre (0.8 + 1.92 / 10) / 1.384, half 1.96 sqrt(0.016 + 0.0096) / 1.384 (z = 1.96)
    low, high = wilson_interval(8, 10)
    z = 1.959963984540054
    centre = (0.8 + z * z / 20) / (1 + z * z / 10)
    half = z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400) / (1 + z * z / 10)
    assert (low, high) == pytest.approx((centre - half, centre + half))
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(50, 100) == pytest.approx((0.4038, 0.5962), abs=1e-4)


@pytest.fixture(scope="module")
def picked(tmp_path_factory):
    out = tmp_path_factory.mktemp("pick") / "run"
    result = _biggrasp("pick", "--gripper", "chameleon_dhef", "--planner", "centroid", "--objects", "builtin", "--layout", "isolated",
                       "--rounds", "2", "--objects-per-round", "2", "--seed", "3", "--workers", "2", "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    return out, json.loads(result.stdout)


def test_pick_prints_rates_with_intervals_and_saves_every_attempt(picked):
    out, summary = picked
    for key in ("grasp_success_rate", "declutter_rate", "attempts", "grasp_success_ci95", "declutter_ci95"):
        assert key in summary
    saved = json.loads((out / "pick.json").read_text())
    rounds = saved["rounds"]
    assert [r["seed"] for r in rounds] == [3, 4] and all(r["objects"] == 2 for r in rounds)
    attempts = [a for r in rounds for a in r["attempts"]]
    assert summary["attempts"] == len(attempts) >= 2
    successes = sum(a["success"] for a in attempts)
    assert summary["grasp_success_rate"] == pytest.approx(successes / len(attempts))
    assert summary["declutter_rate"] == pytest.approx(sum(r["removed"] for r in rounds) / 4)
    low, high = summary["grasp_success_ci95"]
    assert low <= summary["grasp_success_rate"] <= high
    assert sum(summary["reasons"].values()) == len(attempts)
    for r in rounds:  # a round ends for one of the protocol's reasons, and only then
        assert r["end"] in ("clear", "two failures", "no grasp", "attempt limit")
        if r["end"] == "clear":
            assert r["removed"] + sum(len(a["fell_off"]) for a in r["attempts"]) == r["objects"]
    assert all(a["labelled"] < 2000 for a in attempts)  # the centroid planner labels a few hundred pixels, not the view


def test_the_record_holds_depth_grasp_joint_states_object_poses_and_outcomes(picked):
    from biggrasp.record import RunRecord

    out, summary = picked
    record = RunRecord(out / "pick.mcap")
    topics = {t.topic: t.message_count for t in record.topics()}
    n = summary["attempts"]
    assert topics["/pick/attempt"] == n and topics["/camera/depth"] == n and topics["/pick/round"] == 2
    assert topics["/pick/joint_states"] >= 2 * n and topics["/pick/summary"] == 1
    attempts = [m.data for m in record.messages(topics=["/pick/attempt"])]
    assert all(a["reason"] and a["grasp"]["approach"] for a in attempts)
    states = [m.data for m in record.messages(topics=["/pick/joint_states"])]
    assert all(len(s["position_rad"]) == 7 for s in states) and {s["stage"] for s in states} >= {"start", "end"}
    frames = {t.child_frame_id for m in record.messages(topics=["/pick/tf"]) for t in m.data.transforms}
    assert "grasp" in frames and any(f.startswith("object_") for f in frames)


def test_compare_pick_runs_every_gripper_on_the_same_piles(tmp_path):
    out = tmp_path / "cmp"
    result = _biggrasp("compare", "--pick", "--grippers", "chameleon_dhef,suction", "--planners", "centroid", "--rounds", "1",
                       "--objects-per-round", "2", "--seed", "7", "--layout", "isolated", "--replans", "1", "--out", str(out))
    assert result.returncode == 0, result.stderr
    report = json.loads((out / "pick_report.json").read_text())
    assert [(c["gripper"], c["planner"]) for c in report["cells"]] == [("chameleon_dhef", "centroid"), ("suction", "centroid")]
    assert (out / "pick_rates.png").stat().st_size > 0 and "| chameleon_dhef | centroid |" in (out / "pick_report.md").read_text()
    from biggrasp.record import RunRecord

    piles = [m.data for m in RunRecord(out / "compare_pick.mcap").messages(topics=["/scene/document"])]
    assert len(piles) == 2 and piles[0] == piles[1]  # the same pile, object for object, for both grippers
    from biggrasp.record.replay import open_replay

    assert [c["replans"] for c in open_replay(out / "compare_pick.mcap").summary.config["cells"]] == [1, 1]  # --replans reaches every cell


def test_pick_with_a_bignet_checkpoint_attempts_the_networks_grasps(tmp_path, registry):
    from biggrasp.network import BigNetConfig, bignet
    from biggrasp.network.checkpoint import save_checkpoint

    save_checkpoint(tmp_path / "net", bignet("chameleon_dhef", registry=registry, config=BigNetConfig(encoder_channels=(16, 8, 8)), seed=1).eval())
    result = _biggrasp("pick", "--gripper", "chameleon_dhef", "--planner", f"bignet:{tmp_path / 'net.safetensors'}", "--objects", "builtin",
                       "--layout", "isolated", "--rounds", "1", "--objects-per-round", "2", "--seed", "0", "--out", str(tmp_path / "run"), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    attempts = [a for r in json.loads((tmp_path / "run" / "pick.json").read_text())["rounds"] for a in r["attempts"]]
    assert summary["attempts"] == len(attempts) >= 1 and all(a["labelled"] == 1 for a in attempts)  # one pose evaluated per attempt
    wrong = _biggrasp("pick", "--gripper", "jaw", "--planner", f"bignet:{tmp_path / 'net.safetensors'}", "--objects", "builtin",
                      "--rounds", "1", "--out", str(tmp_path / "wrong"))
    assert wrong.returncode == 2 and "trained for gripper 'chameleon_dhef', not 'jaw'" in wrong.stderr
    for argv, message in [(["--planner", "centroid", "--approach", "depth"], "is an option of the bignet planner"),
                          (["--planner", f"bignet:{tmp_path / 'net.safetensors'}", "--approach", "sideways"], "--approach 'sideways'")]:
        refused = _biggrasp("pick", "--gripper", "chameleon_dhef", *argv, "--rounds", "1", "--out", str(tmp_path / "refused"))
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
        assert not (tmp_path / "refused").exists()


def test_demo_ends_with_every_gripper_picking_the_same_pile(tmp_path):
    from biggrasp.record import RunRecord

    result = _biggrasp("demo", "--out", str(tmp_path), "--scenes", "1", "--seed", "4")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("picking the same 1 stacked pile(s) of "))
    assert "from seed 4" in lines[start]
    assert lines[start + 1].split()[:5] == ["gripper", "planner", "attempts", "success", "removed"]
    # bignet runs where a model of the gripper ships (the chameleon's), and only there
    from biggrasp.models import shipped_models

    cells = sorted((g, p) for g in ("chameleon_dhef", "jaw", "suction") for p in ("centroid", "oracle", "bignet") if p != "bignet" or g in shipped_models())
    assert ("chameleon_dhef", "bignet") in cells
    rows = [line.split() for line in lines[start + 2 : start + 2 + len(cells)]]
    assert sorted((r[0], r[1]) for r in rows) == cells
    summaries = {(m.data["gripper"], m.data["planner"]): m.data for m in RunRecord(tmp_path / "demo.mcap").messages(["/demo/pick_summary"])}
    assert len(summaries) == len(cells)
    assert len({s["objects"] for s in summaries.values()}) == 1  # the same pile for every cell
    for r in rows:
        s = summaries[(r[0], r[1])]
        assert int(r[2]) == s["attempts"] >= 1 and 0 <= s["successes"] <= s["attempts"]
        assert r[3] == f"{100 * s['successes'] / s['attempts']:.0f}" and r[4] == "%"
        assert (int(r[5]), r[6], int(r[7])) == (s["removed"], "of", s["objects"])
        assert s["removed"] <= s["objects"] and float(r[8]) > 0
        assert sum(s["reasons"].values()) == s["attempts"]
