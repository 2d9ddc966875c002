"""Where the chameleon kernel's CPU time goes, by Python line, from a `perf` profile of Warp's JIT-loaded code.

    perf record -F 1999 -o /tmp/chameleon.perf -- python benchmarks/chameleon_cpu_profile.py run --seconds 20 [--mode normal] [--seed 0]
    python benchmarks/chameleon_cpu_profile.py report /tmp/chameleon.perf [--top 40]

Warp loads a module's CPU object code from its kernel cache into memory of its own, which `perf` cannot name.
`run` builds the kernel module with clang's `-debug-info-kind=line-tables-only` added to its CPU flags (the
same machine code, with line tables; a cache entry of its own), labels every foreground pixel of one unsettled
s1 scene (along the smoothed normal or straight down, `--mode`) again and again for `--seconds`, and writes
beside the profile where the fused kernel's entry point was loaded and which object holds it. `report` maps
the profile's sampled addresses into that object (`nm`, `addr2line -i`), then each generated C++ line to the
Python line Warp wrote beside it, and prints the share of the kernel's samples per Warp function (inclusive:
inlined functions count in every caller) and per Python line (the innermost generated line; the line number is
in the file of the function, e.g. core/render/heightfield.py for the sampler). On a machine
without hardware counters `perf` samples the cpu-clock; a sample lands on the instruction that waits, often
the first to use a result that came late.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import json
import re
import subprocess
import sys
import time
from pathlib import Path

_LINE_TABLES = " -debug-info-kind=line-tables-only"
_PY_LINE = re.compile(r"//\s*(.*?)\s*<L (\d+)>")


def _run(args: argparse.Namespace) -> None:
    import warp as wp
    from chameleon_scene import chameleon_scene, s1_pipeline

    from biggrasp.plugins.chameleon_dhef import kernel
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.set_module_options({"cpu_compiler_flags": kernel._CPU_FLAGS + _LINE_TABLES}, module=kernel)
    wp.init()
    spec = ChameleonSpec()
    inputs = chameleon_scene(s1_pipeline("none"), args.seed, spec)
    field, points = inputs.field, inputs.points
    axes = inputs.normal if args.mode == "normal" else inputs.vertical
    kernel.evaluate_grasps(field, points, axes, spec, "cpu")  # build and load
    module = kernel._grasp_kernel.module
    (_, block_dim), loaded = next(iter(module.execs.items()))
    forward = ctypes.cast(loaded.get_kernel_hooks(kernel._grasp_kernel).forward, ctypes.c_void_p).value
    folder = Path(wp.config.kernel_cache_dir) / module.get_module_identifier(block_dim)
    objects = sorted(folder.glob("*.o"))
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < args.seconds:
        kernel.evaluate_grasps(field, points, axes, spec, "cpu")
        calls += 1
    elapsed = time.perf_counter() - start
    Path(args.where).write_text(json.dumps({"forward": forward, "object": str(objects[0]), "source": str(next(folder.glob("*.cpp")))}))
    print(f"{args.mode}: {calls * len(points) / elapsed:,.0f} grasps/s over {calls} calls of {len(points):,} grasps; entry point at {forward:#x} in {objects[0]}")


def _report(args: argparse.Namespace) -> None:
    where = json.loads(Path(args.where).read_text())
    obj, source = where["object"], where["source"]
    symbols = subprocess.run(["nm", obj], capture_output=True, text=True, check=True).stdout.splitlines()
    entry = next(int(line.split()[0], 16) for line in symbols if re.search(r"_grasp_kernel_\w+_cpu_forward$", line))
    sections = subprocess.run(["objdump", "-h", obj], capture_output=True, text=True, check=True).stdout.splitlines()
    section, size = next((line.split()[1], int(line.split()[2], 16)) for line in sections if re.search(r"\s\.l?text\s", line) and int(line.split()[2], 16) > 0)
    base = where["forward"] - entry
    ips = subprocess.run(["perf", "script", "-i", args.profile, "-F", "ip"], capture_output=True, text=True, check=True).stdout.split()
    counts = collections.Counter(int(ip, 16) - base for ip in ips if 0 <= int(ip, 16) - base < size)
    inside = sum(counts.values())
    print(f"{len(ips):,} samples, {inside:,} in the chameleon module's code ({100 * inside / max(len(ips), 1):.1f} %)")
    if not inside:
        return
    offsets = sorted(counts)
    lines = subprocess.run(["addr2line", "-a", "-i", "-f", "-e", obj, "-j", section] + [hex(a) for a in offsets], capture_output=True, text=True, check=True).stdout.splitlines()
    frames: dict[int, list[str]] = {}
    for line in lines:
        if line.startswith("0x"):
            current = frames.setdefault(int(line, 16), [])
        else:
            current.append(line)
    python_line = [None]
    for text in Path(source).read_text().splitlines():
        match = _PY_LINE.search(text)
        python_line.append(f"L{match.group(2)}: {match.group(1)[:90]}" if match else python_line[-1])
    by_function: collections.Counter = collections.Counter()
    by_line: collections.Counter = collections.Counter()
    for offset, n in counts.items():
        functions, places = frames[offset][0::2], frames[offset][1::2]
        for name in set(functions):
            by_function[re.sub(r"_0$|_[0-9a-f]{8}", "", name.split("(")[0])] += n
        generated = [p for p in places if p.split(":")[0].endswith(".cpp") and p.split(":")[-1].split()[0].isdigit()]
        number = int(generated[0].split(":")[-1].split()[0]) if generated else 0
        by_line[python_line[number] if 0 < number < len(python_line) and python_line[number] else "(no line)"] += n
    print("== per Warp function, inclusive")
    for name, n in by_function.most_common(args.top):
        print(f"{100 * n / inside:6.1f} %  {name[:100]}")
    print("== per Python line (innermost generated line)")
    for name, n in by_line.most_common(args.top):
        print(f"{100 * n / inside:6.1f} %  {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="label a scene again and again (run it under perf record)")
    run.add_argument("--seconds", type=float, default=20.0)
    run.add_argument("--mode", choices=("normal", "vertical"), default="normal")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--where", default="/tmp/chameleon_cpu_profile.json", help="where to write the entry point and object")
    report = sub.add_parser("report", help="map a perf profile of `run` to Python lines")
    report.add_argument("profile")
    report.add_argument("--top", type=int, default=40)
    report.add_argument("--where", default="/tmp/chameleon_cpu_profile.json")
    args = parser.parse_args()
    (_run if args.command == "run" else _report)(args)


if __name__ == "__main__":
    sys.exit(main())
