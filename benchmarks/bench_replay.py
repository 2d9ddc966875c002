"""Run records: how fast replay reads them, and what recording costs the commands that write them.

    python benchmarks/bench_replay.py [--demo-scenes 2] [--copies 100] [--read-repeats 3] [--baseline GIT_REF]
        [--rounds 2] [--pick-rounds 3] [--commands demo,generate,pick] [--skip-overhead] [--skip-read]

Read throughput. A real ``biggrasp demo`` record (240 x 240 s1 scenes on the built-in objects, every installed
gripper, `--demo-scenes` scenes) is made first; its steps are then recorded again `--copies` times over into
one large record (the same images, maps, meshes and JSON with shifted log times, written by `Recorder` as the
commands write them), so the file holds real data at a realistic compression ratio (printed, with the
uncompressed size: MB of file per second depend on it). On that file it times, in MB of file per second of
wall time and per CPU second of all the process's threads (on a shared machine the wall time says how busy
the machine was as much as what the read costs), each read `--read-repeats` times in a fresh process:
  - ``RunRecord.messages()``: every message read and decoded (protobuf and JSON);
  - ``Replay.steps()``: the typed steps, images as NumPy arrays;
  - ``timeline()``: the rows ``biggrasp replay`` prints (steps plus per-image statistics);
  - the same record cut 1 KiB before its end (a crashed run: no footer, no index), ``RunRecord.messages()``;
  - without `--baseline`: the mcap library's indexed reader with the same decoders, for comparison.
With ``--baseline main`` (any git revision) the same reads of biggrasp as it was at that revision (``git
archive`` of core/, imported in place of the installed package) alternate with the current code's, and the
medians' ratios are printed: the before and after of a change, measured in one run.

Outside readers. The demo record cut at 42 evenly spaced offsets: how many messages `RunRecord` and the
``mcap`` library's readers return from each cut file, and what they raise (docs/mcap.md quotes this).

Recording overhead. Runs ``demo``, ``generate`` and ``pick`` in this process through the CLI entry point, each
once with the real `Recorder` and once with a stand-in that accepts the same calls and writes nothing,
alternating `--rounds` times; it prints the median wall times, the overhead ratio ``with / without - 1``, and
the seconds spent recording in the recorded runs (inside `Recorder` calls and the `log_scene`, `log_view`,
`log_labels` helpers that build the messages; their share of the run is the part of the overhead that does
not depend on machine noise). ``generate`` records JSON per shard and scene 0's view, so
its overhead is small; ``demo`` records every image and map; ``pick`` (the chameleon with the centroid planner
on `--pick-rounds` stacked piles of 5 built-in objects, one worker) records every attempt's view, grasp, stage
ends and pose samples; its runs without recording also take no pose samples (``sample_s`` None), and the time
spent sampling counts as recording. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

TIMED_METHODS = ("log_json", "log_event", "log_depth", "log_mask", "log_ids", "log_rgb", "log_camera", "log_transforms", "log_meshes",
                 "flush", "close")


def make_demo_record(out: Path, scenes: int) -> Path:
    code = _quiet_run(["demo", "--out", str(out / "demo"), "--scenes", str(scenes), "--settle", "none"])
    if code != 0:
        raise SystemExit(f"demo failed with status {code}")
    return out / "demo" / "demo.mcap"


def copy_record(source: Path, target: Path, copies: int) -> Path:
    """`source`'s steps recorded `copies` times into `target` with `Recorder`, log times shifted per copy."""
    from biggrasp.record import MeshEntity, Recorder
    from biggrasp.record.replay import EventStep, LabelStep, SceneStep, open_replay

    run = open_replay(source)
    steps = list(run.steps())
    span = max(s.time_ns for s in steps) - min(s.time_ns for s in steps) + 1
    with Recorder(target, command=run.summary.command or "demo", config=run.summary.config, seed=run.summary.seed, argv=run.summary.argv) as rec:
        for k in range(copies):
            shift = k * span
            for step in steps:
                t = step.time_ns + shift
                if isinstance(step, SceneStep):
                    if step.document is not None:
                        rec.log_json("/scene/document", step.document, time_ns=t, schema_name="biggrasp.SceneDocument")
                    rec.log_meshes("/scene/meshes", [MeshEntity(id=o.id, vertices=o.vertices, faces=o.faces, pose=o.pose, metadata=o.metadata)
                                                     for o in step.objects], frame_id="world", time_ns=t)
                    rec.log_transforms("/tf", [("world", "camera", step.T_world_camera)], time_ns=t)
                    rec.log_camera("/camera/calibration", K=step.K, width=step.width, height=step.height, frame_id="camera", time_ns=t)
                    for name, image in step.images.items():
                        topic = f"/camera/{name}"
                        if image.dtype == bool:
                            rec.log_mask(topic, image, frame_id="camera", time_ns=t)
                        elif image.dtype.kind == "u":
                            rec.log_ids(topic, image, frame_id="camera", time_ns=t)
                        else:
                            rec.log_depth(topic, image, frame_id="camera", time_ns=t)
                elif isinstance(step, LabelStep):
                    if step.mask is not None:
                        rec.log_mask(f"/labels/{step.gripper}/mask", step.mask, frame_id="camera", time_ns=t)
                    for name, channel in step.channels.items():
                        rec.log_depth(f"/labels/{step.gripper}/{name}", channel, frame_id="camera", time_ns=t)
                elif isinstance(step, EventStep) and step.topic not in ("/run/info", "/run/end"):
                    rec.log_json(step.topic, step.data, time_ns=t, schema_name=step.schema_name)
            rec.flush()
    return target


def outside_readers(source: Path, tmp: Path, cuts: int = 42) -> None:
    """Messages returned by RunRecord and by the mcap library's readers from `source` cut at `cuts` offsets."""
    import io
    from collections import Counter

    from mcap.reader import NonSeekingReader, make_reader

    from biggrasp.record import RunRecord

    data = source.read_bytes()

    def count(messages) -> tuple[int, str | None]:
        n = 0
        try:
            for _ in messages():
                n += 1
        except Exception as error:  # noqa: BLE001 - what each reader raises is the figure
            return n, type(error).__name__
        return n, None

    readers = {
        "RunRecord(path).messages()": None,
        "make_reader(f).iter_messages()": lambda b: make_reader(io.BytesIO(b)).iter_messages(),
        "NonSeekingReader(f).iter_messages()": lambda b: NonSeekingReader(io.BytesIO(b)).iter_messages(),
        "NonSeekingReader(f).iter_messages(log_time_order=False)": lambda b: NonSeekingReader(io.BytesIO(b)).iter_messages(log_time_order=False),
    }
    totals = Counter()
    same = Counter()
    raised: dict[str, Counter] = {name: Counter() for name in readers}
    path = tmp / "cut_outside.mcap"
    for k in range(1, cuts + 1):
        cut = data[: len(data) * k // (cuts + 1)]
        path.write_bytes(cut)
        ours = sum(1 for _ in RunRecord(path).messages())
        for name, reader in readers.items():
            n, error = (ours, None) if reader is None else count(lambda: reader(cut))
            totals[name] += n
            same[name] += n == ours
            if error:
                raised[name][error] += 1
    print(f"outside readers on the demo record ({len(data)} bytes) cut at {cuts} offsets:")
    for name in readers:
        print(f"  {name:58s} {totals[name]:6d} messages in all; as many as RunRecord at {same[name]} cuts; raised {dict(raised[name]) or 'nothing'}")


READS = {  # name -> (label, whether it reads the cut file)
    "mcap": ("mcap make_reader + decode (RunRecord before)", False),
    "messages": ("RunRecord.messages() (decode all)", False),
    "steps": ("Replay.steps() (typed, arrays)", False),
    "timeline": ("timeline() (what 'replay' prints)", False),
    "cut": ("cut 1 KiB short: RunRecord.messages()", True),
}


def measure_reads(big: Path, cut: Path, names: list[str]) -> dict[str, tuple[float, float, int]]:
    """name -> (wall seconds, CPU seconds of every thread of this process, items) of each read in `READS`."""
    from biggrasp.record import RunRecord
    from biggrasp.record.replay import open_replay
    from biggrasp.record.timeline import timeline

    work = {
        "mcap": lambda: mcap_reader_messages(big),
        "messages": lambda: sum(1 for _ in RunRecord(big).messages()),
        "steps": lambda: sum(1 for _ in open_replay(big).steps()),
        "timeline": lambda: sum(1 for _ in timeline(open_replay(big))),
        "cut": lambda: sum(1 for _ in RunRecord(cut).messages()),
    }
    results = {}
    for name in names:
        t0, c0 = time.perf_counter(), time.process_time()
        count = work[name]()
        results[name] = (time.perf_counter() - t0, time.process_time() - c0, count)
    return results


def _measure_in_subprocess(root: Path | None, big: Path, cut: Path, names: list[str]) -> dict[str, tuple[float, float, int]]:
    """`measure_reads` in a fresh interpreter that imports biggrasp from `root` (a source tree whose
    ``biggrasp`` folder is the package; None: the installed one)."""
    import json
    import subprocess

    command = [sys.executable, str(Path(__file__).resolve()), "--measure", str(big), str(cut), ",".join(names)]
    env = dict(os.environ, BENCH_REPLAY_ROOT=str(root) if root is not None else "")
    done = subprocess.run(command, env=env, check=True, capture_output=True, text=True)
    return {name: tuple(value) for name, value in json.loads(done.stdout.strip().splitlines()[-1]).items()}


def baseline_tree(ref: str, tmp: Path) -> Path:
    """biggrasp's package as it was at git revision `ref` (``git archive`` of core/), as a folder to import from."""
    import subprocess
    import tarfile

    repo = Path(__file__).resolve().parents[1]
    archive = tmp / "baseline.tar"
    with open(archive, "wb") as out:
        subprocess.run(["git", "-C", str(repo), "archive", ref, "core"], stdout=out, check=True)
    root = tmp / "baseline"
    with tarfile.open(archive) as tar:
        tar.extractall(root, filter="data")
    (root / "core").rename(root / "biggrasp")
    return root


def read_throughput(args, tmp: Path) -> None:
    t0 = time.perf_counter()
    source = make_demo_record(tmp, args.demo_scenes)
    print(f"demo record: {source.stat().st_size} bytes, {args.demo_scenes} scenes ({time.perf_counter() - t0:.1f} s)")
    outside_readers(source, tmp)
    t0 = time.perf_counter()
    big = copy_record(source, tmp / "big.mcap", args.copies)
    size = big.stat().st_size
    uncompressed = uncompressed_size(big)
    print(f"copied {args.copies} times: {big} {size} bytes ({size / 1e6:.1f} MB; {uncompressed / 1e6:.1f} MB uncompressed, "
          f"ratio {uncompressed / size:.2f}) in {time.perf_counter() - t0:.1f} s")
    cut = tmp / "cut.mcap"
    with open(big, "rb") as src, open(cut, "wb") as dst:
        dst.write(src.read(size - 1024))
    compare_reads(args, big, cut, tmp)


def compare_reads(args, big: Path, cut: Path, tmp: Path) -> None:
    """The `READS` of `big` (and `cut`, it cut 1 KiB short), repeated, alternating with the baseline if any."""
    size, uncompressed = big.stat().st_size, uncompressed_size(big)
    names = [n for n in READS if n != "mcap" or args.baseline is None]
    variants: dict[str, Path | None] = {"current": None}
    if args.baseline is not None:
        variants = {f"baseline {args.baseline}": baseline_tree(args.baseline, tmp), "current": None}
    runs: dict[str, list[dict[str, tuple[float, float, int]]]] = {v: [] for v in variants}
    print(f"read throughput (MB of file per second of wall time; CPU seconds of all threads beside it), "
          f"{args.read_repeats} alternating repeats, each in a fresh process:")
    for r in range(args.read_repeats):
        order = list(variants) if r % 2 == 0 else list(variants)[::-1]
        for variant in order:
            result = _measure_in_subprocess(variants[variant], big, cut, names)
            runs[variant].append(result)
            for name in names:
                wall, cpu, count = result[name]
                file_size = size - 1024 if READS[name][1] else size
                print(f"  {variant:18s} {READS[name][0]:44s} {wall:7.2f} s  {file_size / 1e6 / wall:7.1f} MB/s  "
                      f"(CPU {cpu:6.2f} s, {file_size / 1e6 / cpu:6.1f} MB per CPU second; {count} items)")
    print("medians:")
    medians = {}
    for variant in variants:
        for name in names:
            file_size = size - 1024 if READS[name][1] else size
            wall = statistics.median(run[name][0] for run in runs[variant])
            cpu = statistics.median(run[name][1] for run in runs[variant])
            medians[variant, name] = (file_size / 1e6 / wall, file_size / 1e6 / cpu)
            print(f"  {variant:18s} {READS[name][0]:44s} {file_size / 1e6 / wall:7.1f} MB/s wall, {file_size / 1e6 / cpu:7.1f} MB per CPU s"
                  f" ({uncompressed / 1e6 / wall:7.1f} MB/s uncompressed)")
    rates = {name: medians["current", name][0] for name in names}
    print(f"read: {rates['messages']:.1f} MB/s messages, {rates['steps']:.1f} MB/s steps, {rates['timeline']:.1f} MB/s timeline, "
          f"{rates['cut']:.1f} MB/s cut file (target >= 200 MB/s; medians of wall time)")
    if args.baseline is not None:
        base = f"baseline {args.baseline}"
        print("current / baseline: " + ", ".join(
            f"{name} {medians['current', name][0] / medians[base, name][0]:.2f} x wall, {medians['current', name][1] / medians[base, name][1]:.2f} x CPU"
            for name in names))
    else:
        print(f"the mcap library's indexed reader with the same decoders {rates['mcap']:.1f} MB/s: RunRecord {rates['messages'] / rates['mcap']:.2f} x")


def uncompressed_size(path: Path) -> int:
    """Bytes of a complete record's chunks once decompressed (from its chunk index)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sum(c.uncompressed_size for c in make_reader(f).get_summary().chunk_indexes)


def mcap_reader_messages(path: Path) -> int:
    """Every message of a complete record through the mcap library's indexed reader (CRCs checked, log-time
    order) and the decoders RunRecord uses: how RunRecord read a complete file before `biggrasp.record.indexed`."""
    from mcap.reader import make_reader

    from biggrasp.record import RunRecord

    factories = RunRecord(path)._decoders()
    decoders = {}
    count = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=True):
            decode = decoders.get(channel.id)
            if decode is None:
                decode = decoders[channel.id] = next(d for d in (fa.decoder_for(channel.message_encoding, schema) for fa in factories) if d is not None)
            decode(message.data)
            count += 1
    return count


class _NoRecorder:
    """Accepts every `Recorder` call and writes nothing (the 'without recording' runs)."""

    last_time_ns = 0

    def __init__(self, path, **kwargs) -> None:
        self.path = Path(path)
        self.closed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.closed = True

    def __getattr__(self, name):
        if name.startswith("log_") or name in ("flush", "close"):
            return lambda *a, **k: None
        raise AttributeError(name)


def _timer(spent: list[float], depth: list[int]):
    """A decorator adding the seconds of outermost calls to `spent[0]` (nested timed calls count once)."""
    def wrap(function):
        @functools.wraps(function)
        def timed_function(*a, **k):
            depth[0] += 1
            t0 = time.perf_counter()
            try:
                return function(*a, **k)
            finally:
                depth[0] -= 1
                if depth[0] == 0:
                    spent[0] += time.perf_counter() - t0
        return timed_function
    return wrap


def _timed_recorder(spent: list[float], depth: list[int]):
    """A `Recorder` subclass timing its constructor and every log call into `spent[0]`."""
    from biggrasp.record.recorder import Recorder

    wrap = _timer(spent, depth)
    namespace = {name: wrap(getattr(Recorder, name)) for name in TIMED_METHODS}
    namespace["__init__"] = wrap(Recorder.__init__)
    return type("TimedRecorder", (Recorder,), namespace)


TOPIC_HELPERS = ("log_scene", "log_view", "log_labels")  # build the messages (meshes, images) and call the Recorder


def _quiet_run(argv: list[str]) -> int:
    """The CLI entry point with its tables and progress bars sent to /dev/null."""
    import contextlib

    from biggrasp.cli.main import run

    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        return run(argv)


def overhead(args, tmp: Path) -> None:
    import biggrasp.record as record_package
    import biggrasp.record.topics as topics

    config = tmp / "gen.yaml"
    config.write_text("clutter: {min_objects: 10, max_objects: 10}\n")
    commands = {
        "demo": lambda out: ["demo", "--out", str(out), "--scenes", str(args.overhead_scenes), "--settle", "none"],
        "generate": lambda out: ["generate", "--out", str(out), "--scenes", str(args.generate_scenes), "--grippers", "chameleon_dhef",
                                 "--workers", "1", "--shard-size", "4", "--settle", "none", "--config", str(config)],
        "pick": lambda out: ["pick", "--gripper", "chameleon_dhef", "--planner", "centroid", "--objects", "builtin", "--layout", "stacked",
                             "--rounds", str(args.pick_rounds), "--objects-per-round", "5", "--seed", "0", "--workers", "1", "--out", str(out)],
    }
    commands = {name: argv for name, argv in commands.items() if name in args.commands.split(",")}
    import biggrasp.sim.benchmark as pick_benchmark
    from biggrasp.sim.pick import PickSimulation

    real_round, real_sample = pick_benchmark.run_round, PickSimulation._sample

    def unsampled_round(config, index):  # the runs without recording take no pose samples either
        return real_round(config.model_copy(update={"sample_s": None}), index)
    real = record_package.Recorder
    helpers = {name: getattr(topics, name) for name in TOPIC_HELPERS}
    print("recording overhead (same command with the real Recorder and with a stand-in that writes nothing, alternating;"
          " one warm-up run of each command first, not counted):")
    try:
        for name, argv in commands.items():
            if _quiet_run(argv(tmp / f"{name}-warmup")) != 0:
                raise SystemExit(f"{name} warm-up run failed")
            times = {"with": [], "without": []}
            cpu = {"with": [], "without": []}
            inside = []
            for r in range(args.rounds):
                for mode in ("with", "without") if r % 2 == 0 else ("without", "with"):
                    spent, depth = [0.0], [0]
                    record_package.Recorder = _timed_recorder(spent, depth) if mode == "with" else _NoRecorder
                    for helper, function in helpers.items():
                        setattr(topics, helper, _timer(spent, depth)(function))
                    pick_benchmark.run_round = real_round if mode == "with" else unsampled_round
                    PickSimulation._sample = _timer(spent, depth)(real_sample)
                    out = tmp / f"{name}-{mode}-{r}"
                    t0, c0 = time.perf_counter(), time.process_time()
                    code = _quiet_run(argv(out))
                    seconds, cpu_s = time.perf_counter() - t0, time.process_time() - c0
                    if code != 0:
                        raise SystemExit(f"{name} ({mode} recording) failed with status {code}")
                    times[mode].append(seconds)
                    cpu[mode].append(cpu_s)
                    if mode == "with":
                        inside.append(spent[0])
                    print(f"  {name:8s} round {r} {mode:7s} recording: {seconds:7.2f} s (CPU {cpu_s:7.2f} s)" + (f" ({spent[0]:.3f} s recording)" if mode == "with" else ""))
            w, wo = statistics.median(times["with"]), statistics.median(times["without"])
            cw, cwo = statistics.median(cpu["with"]), statistics.median(cpu["without"])
            share = statistics.median(i / t for i, t in zip(inside, times["with"]))
            print(f"{name}: median {w:.2f} s with recording, {wo:.2f} s without: overhead {100 * (w / wo - 1):+.1f} % "
                  f"(target <= 5 %); CPU {cw:.2f} s with, {cwo:.2f} s without: {100 * (cw / cwo - 1):+.1f} %; "
                  f"time inside recording calls {statistics.median(inside):.3f} s = {100 * share:.2f} % of the recorded run")
    finally:
        record_package.Recorder = real
        for helper, function in helpers.items():
            setattr(topics, helper, function)
        pick_benchmark.run_round, PickSimulation._sample = real_round, real_sample


def main() -> None:
    if sys.argv[1:2] == ["--measure"]:  # a child of read_throughput: python bench_replay.py --measure BIG CUT NAMES
        import json

        big, cut, names = sys.argv[2:5]
        print(json.dumps(measure_reads(Path(big), Path(cut), names.split(","))))
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--demo-scenes", type=int, default=2, help="scenes of the demo record that is copied")
    parser.add_argument("--copies", type=int, default=100, help="copies of the demo's steps in the large record")
    parser.add_argument("--overhead-scenes", type=int, default=2, help="demo scenes per overhead run")
    parser.add_argument("--generate-scenes", type=int, default=8, help="generate scenes per overhead run")
    parser.add_argument("--pick-rounds", type=int, default=3, help="piles per pick overhead run")
    parser.add_argument("--commands", default="demo,generate,pick", help="commands whose recording overhead is measured")
    parser.add_argument("--rounds", type=int, default=2, help="runs with and without recording, each")
    parser.add_argument("--read-repeats", type=int, default=3, help="alternating repeats of the read timings")
    parser.add_argument("--baseline", metavar="GIT_REF", help="also time the reads of biggrasp as it was at this git revision "
                        "(e.g. main), alternating with the current code")
    parser.add_argument("--skip-read", action="store_true")
    parser.add_argument("--skip-overhead", action="store_true")
    args = parser.parse_args()
    print(f"{platform.node()}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as folder:
        tmp = Path(folder)
        if not args.skip_read:
            read_throughput(args, tmp)
        if not args.skip_overhead:
            overhead(args, tmp)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    if os.environ.get("BENCH_REPLAY_ROOT"):  # a baseline's source tree comes before the installed package
        sys.path.insert(0, os.environ["BENCH_REPLAY_ROOT"])
    main()
