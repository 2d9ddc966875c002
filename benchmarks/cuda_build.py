"""Registers, stack and spills of a Warp module's CUDA kernels, built offline (no GPU needed).

    python benchmarks/cuda_build.py [--module biggrasp.plugins.chameleon_dhef.kernel] [--source FILE.py] [--arch 90]

Warp generates the module's CUDA source and compiles it to PTX with its own NVRTC (`wp.compile_aot_module`);
the CUDA toolkit's `ptxas -v` then assembles that PTX for sm_<arch> and reports, per kernel, the registers
a thread takes, its stack frame (arrays indexed at run time and registers spilled to local memory live
there) and the bytes of spill stores and loads. `--source` builds a module from a file instead (for example
an older version of a kernel, `git show REV:plugins/chameleon_dhef/kernel.py > /tmp/old_kernel.py`), so two
versions can be printed side by side. Where ptxas is older than Warp's NVRTC, the PTX's `.version` line is
lowered to the one ptxas names; ptxas then refuses any instruction it does not know, so what it reports is
for code it fully assembled. On a GPU, `wp.get_cuda_kernel_properties` gives the driver's own figures.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_ENTRY = re.compile(r"Compiling entry function '(\w+?)_[0-9a-f]{8}_cuda_kernel_forward'")
_FRAME = re.compile(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads")
_REGS = re.compile(r"Used (\d+) registers")
_PTX_VERSION = re.compile(r"Unsupported \.version [\d.]+; current version is '([\d.]+)'")


def _load(module: str, source: str | None):
    if source is None:
        return importlib.import_module(module)
    spec = importlib.util.spec_from_file_location(Path(source).stem, source)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _ptxas(ptx: Path, arch: int) -> str:
    """`ptxas -v` output for the PTX file, lowering its .version once if ptxas asks for that."""
    ptxas = shutil.which("ptxas")
    if ptxas is None:
        raise SystemExit("ptxas (CUDA toolkit) not found on PATH")
    cmd = [ptxas, f"-arch=sm_{arch}", "-v", str(ptx), "-o", str(ptx.with_suffix(".cubin"))]
    run = subprocess.run(cmd, capture_output=True, text=True)
    lowered = _PTX_VERSION.search(run.stderr)
    if run.returncode != 0 and lowered:
        text = re.sub(r"^\.version [\d.]+", f".version {lowered.group(1)}", ptx.read_text(), count=1, flags=re.M)
        ptx.write_text(text)
        run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"ptxas failed:\n{run.stderr}")
    return run.stdout + run.stderr


def kernel_resources(module, arch: int) -> list[tuple[str, int, int, int, int]]:
    """(kernel, registers, stack frame B, spill stores B, spill loads B) of each kernel of `module`, built for sm_<arch>."""
    import warp as wp

    with tempfile.TemporaryDirectory() as tmp:
        (ptx,) = wp.compile_aot_module(module, arch=arch, module_dir=tmp, use_ptx=True)
        report = _ptxas(Path(ptx), arch)
    rows = []
    name = None
    frame = None
    for line in report.splitlines():
        if m := _ENTRY.search(line):
            name = m.group(1)
        elif m := _FRAME.search(line):
            frame = tuple(int(v) for v in m.groups())
        elif (m := _REGS.search(line)) and name is not None and frame is not None:
            rows.append((name, int(m.group(1)), *frame))
            name = frame = None
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--module", default="biggrasp.plugins.chameleon_dhef.kernel")
    parser.add_argument("--source", default=None, help="build the module from this .py file instead")
    parser.add_argument("--arch", type=int, default=90)
    args = parser.parse_args()

    import warp as wp

    wp.config.quiet = True
    wp.init()
    module = _load(args.module, args.source)
    print(f"# {args.source or args.module}: warp {wp.__version__}, sm_{args.arch}")
    print(f"{'kernel':<28} {'registers':>9} {'stack B':>8} {'spill stores B':>14} {'spill loads B':>13}")
    for name, regs, stack, stores, loads in kernel_resources(module, args.arch):
        print(f"{name:<28} {regs:9d} {stack:8d} {stores:14d} {loads:13d}")


if __name__ == "__main__":
    main()
