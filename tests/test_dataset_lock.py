"""One writer per dataset: the lock file, stale locks, and two `generate` runs racing for one new folder."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from biggrasp.data.lock import LOCK_FILE, DatasetLock, DatasetLockedError, LockHolder, read_holder, this_process
from biggrasp.errors import DatasetError

HOLD_LOCK = """
import sys, time
from biggrasp.data.lock import DatasetLock
lock = DatasetLock(sys.argv[1], command="test holder").acquire()
print("held", flush=True)
time.sleep(600)
"""


def holder_process(directory: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(directory)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def write_lock(directory: Path, holder: LockHolder, age_s: float = 0.0) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    path.write_text(json.dumps(holder.__dict__))
    stamp = time.time() - age_s
    os.utime(path, (stamp, stamp))


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    folder = tmp_path / "ds"
    with DatasetLock(folder, command="first") as lock:
        assert lock.held and (folder / LOCK_FILE).is_file()
        with pytest.raises(DatasetLockedError, match=rf"pid {os.getpid()} on {socket.gethostname()} \(first, since .*\); lock file .*{LOCK_FILE}"):
            DatasetLock(folder).acquire()
        other = subprocess.run([sys.executable, "-c", "import sys; from biggrasp.data.lock import DatasetLock; DatasetLock(sys.argv[1]).acquire()", str(folder)],
                               capture_output=True, text=True)
        assert other.returncode != 0 and "DatasetLockedError" in other.stderr and f"pid {os.getpid()}" in other.stderr
    assert not (folder / LOCK_FILE).exists()
    assert not folder.exists()  # the lock made the folder and nothing was put in it


def test_the_lock_of_a_killed_process_is_replaced(tmp_path):
    folder = tmp_path / "ds"
    proc = holder_process(folder)
    with pytest.raises(DatasetLockedError, match=f"pid {proc.pid}"):
        DatasetLock(folder).acquire()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert read_holder(folder).pid == proc.pid  # the file outlives its holder
    with DatasetLock(folder) as lock:
        stale, why = lock.replaced
        assert stale.pid == proc.pid and why == f"process {proc.pid} is gone"
        assert read_holder(folder).pid == os.getpid()


def test_a_lock_whose_pid_now_runs_another_process_is_stale(tmp_path):
    reused = this_process("old")
    write_lock(tmp_path, LockHolder(**{**reused.__dict__, "process_start": (reused.process_start or 0) + 12345}))
    if reused.process_start is None:
        pytest.skip("no /proc/PID/stat here: pid reuse cannot be told apart")
    with DatasetLock(tmp_path) as lock:
        assert lock.replaced[1] == f"pid {os.getpid()} now belongs to another process"


def test_a_lock_of_another_machine_is_kept_until_its_heartbeat_stops(tmp_path):
    elsewhere = LockHolder(pid=4242, host="node-b", command="biggrasp generate", started="2026-01-01T00:00:00+00:00", token="t", boot_id="x",
                           pid_namespace="pid:[1]", process_start=7)
    write_lock(tmp_path, elsewhere, age_s=30.0)
    with pytest.raises(DatasetLockedError, match="pid 4242 on node-b .*delete the lock file"):
        DatasetLock(tmp_path).acquire()
    write_lock(tmp_path, elsewhere, age_s=301.0)
    with DatasetLock(tmp_path) as lock:
        assert lock.replaced[0] == elsewhere and lock.replaced[1].startswith("its heartbeat stopped 30")


def test_the_holder_refreshes_its_lock_and_notices_losing_it(tmp_path):
    with DatasetLock(tmp_path, heartbeat_s=0.05) as lock:
        path = tmp_path / LOCK_FILE
        old = time.time() - 100
        os.utime(path, (old, old))
        time.sleep(0.3)
        assert time.time() - path.stat().st_mtime < 5
        lock.check()
        path.unlink()
        with pytest.raises(DatasetError, match="lost the dataset's writer lock"):
            lock.check()
    assert tmp_path.is_dir()  # a folder that existed before stays


def test_an_unreadable_lock_file_is_waited_for_then_replaced(tmp_path):
    (tmp_path / LOCK_FILE).write_text("")
    old = time.time() - 60
    os.utime(tmp_path / LOCK_FILE, (old, old))
    with DatasetLock(tmp_path) as lock:
        assert lock.replaced == (None, "its lock file has been unreadable for 60 s")


def test_a_file_in_the_way_is_one_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError, match="exists and is not a directory"):
        DatasetLock(tmp_path / "file").acquire()
    with pytest.raises(DatasetError, match="a file is in its path"):
        DatasetLock(tmp_path / "file" / "ds").acquire()


def test_plan_dataset_refuses_while_another_process_writes(tmp_path, registry):
    from biggrasp.data.generate import plan_dataset
    from biggrasp.pipeline import PipelineConfig

    folder = tmp_path / "ds"
    proc = holder_process(folder)
    try:
        with pytest.raises(DatasetLockedError, match=f"pid {proc.pid}"):
            plan_dataset(folder, num_scenes=2, grippers=["chameleon_dhef"], pipeline=PipelineConfig.for_scenario("s1"), base_seed=0, registry=registry)
        assert sorted(p.name for p in folder.iterdir()) == [LOCK_FILE]  # nothing was created
    finally:
        proc.kill()
        proc.wait()


# ---------------------------------------------------------------------------------------------- the race

RACE_SCENES = 2


def race(tmp_path, registry, trials: int) -> dict[str, Counter]:
    """`trials` races of two `generate` runs into one new folder, with the same spec and with different specs.

    Each run is a command sent to its own long-lived server process (tests/cli_server.py) with the same start
    time, so both start together. After each race the dataset must verify and its stored labels must equal the
    labels of its stored scenes computed with the spec dataset.json names. Returns the outcomes counted.
    """
    from cli_server import CliServer

    from biggrasp.data import DatasetReader, read_layout, verify
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    config = tmp_path / "small.yaml"
    config.write_text("clutter: {min_objects: 1, max_objects: 2}\n")
    servers = [CliServer(), CliServer()]
    outcomes: dict[str, Counter] = {"same spec": Counter(), "different specs": Counter()}
    gripper = registry.gripper("chameleon_dhef")
    pipelines: dict[str, ScenePipeline] = {}
    try:
        for kind, extra in (("same spec", ([], [])), ("different specs", ([], ["--set", "friction=0.5"]))):
            for trial in range(trials):
                out = tmp_path / f"{kind.replace(' ', '_')}_{trial}"
                start = time.time() + 0.5
                for server, more in zip(servers, extra):
                    server.send(["generate", "--out", out, "--grippers", "chameleon_dhef", "--scenes", RACE_SCENES, "--shard-size", 1, "--workers", 1, "--config", config, *more], start_at=start)
                replies = [server.receive(300) for server in servers]
                assert all(r is not None for r in replies), f"{kind} trial {trial}: a run hung"
                for r in replies:
                    assert "Traceback" not in r["stderr"] and r["code"] in (0, 2), r["stderr"]
                codes = tuple(r["code"] for r in replies)
                refused = [r["stderr"] for r in replies if r["code"] == 2]
                if kind == "different specs":
                    assert codes.count(0) == 1, f"trial {trial}: both writers of different specs succeeded"
                for text in refused:
                    assert text.count("error:") == 1
                    assert "another biggrasp is writing this dataset" in text or "holds a dataset of another layout" in text, text
                outcome = "both finished (one after the other)" if codes == (0, 0) else (
                    "one refused: lock held" if any("another biggrasp is writing" in t for t in refused) else "one refused: other layout")
                outcomes[kind][outcome] += 1
                # the dataset left behind agrees with its metadata
                assert verify(out) == []
                layout = read_layout(out)
                spec_json = layout.grippers["chameleon_dhef"].spec
                winner = [i for i, c in enumerate(codes) if c == 0]
                expected_friction = 0.5 if kind == "different specs" and winner == [1] else 0.99
                assert spec_json["friction"] == expected_friction
                key = json.dumps(layout.pipeline, sort_keys=True)
                if key not in pipelines:
                    pipelines[key] = ScenePipeline(PipelineConfig.parse(layout.pipeline), registry)
                pipeline = pipelines[key]
                model = gripper.contact_model(gripper.spec_model.parse(spec_json), "cpu")
                reader = DatasetReader(out)
                for i in range(RACE_SCENES):
                    stored = reader.read_scene(i)
                    scene = pipeline.resolve(stored.document)
                    view = pipeline.render(scene)
                    assert np.array_equal(view.depth, stored.depth)
                    labels = model.label(view, scene).select(layout.grippers["chameleon_dhef"].maps)
                    ours = stored.labels["chameleon_dhef"]
                    assert np.array_equal(labels.mask, ours.mask)
                    for name, schema in layout.grippers["chameleon_dhef"].maps.items():
                        assert np.array_equal(np.asarray(labels.maps[name]).astype(schema.dtype), ours.maps[name]), f"{kind} trial {trial}: scene {i} {name}"
    finally:
        for server in servers:
            server.stop()
    return outcomes


def test_two_writers_racing_for_one_folder_never_mix(tmp_path, registry):
    outcomes = race(tmp_path, registry, trials=2)
    print({k: dict(v) for k, v in outcomes.items()})


@pytest.mark.slow
def test_two_writers_racing_for_one_folder_never_mix_in_20_trials_each(tmp_path, registry):
    outcomes = race(tmp_path, registry, trials=20)
    print({k: dict(v) for k, v in outcomes.items()})
    assert sum(outcomes["same spec"].values()) == sum(outcomes["different specs"].values()) == 20
