"""Where a whole call of the suction and jaw kernels' launchers spends its time, against their host work before
the kernels read and checked the poses themselves (used by bench_grippers.py --stages).

The new path is the launcher itself, timed by `biggrasp.stage_times.StageTimes` (each lap waits for the
device): poses in (shape checks, the float64 poses handed to the device as they are), outputs (allocated,
not zeroed), field in, kernel (which now rounds and checks every pose), results out (the first bad pose read
back, the outputs copied to NumPy). The old path is the launchers' host work at commit 5754b47, everything
but the launch, as it was: `frame_arrays` (finite and a_z > 0 checks in NumPy, float32 copies of the
points and rotations, contiguous copies of the three frame columns), four float32 arrays copied to the
device, zeroed outputs, the height field copied (also on the CPU), and the outputs copied back. Both are
run alternately on the same poses; each stage's median over the repeats is reported.
"""

from __future__ import annotations

import statistics

import numpy as np
import warp as wp

from biggrasp.grasps import GraspPoses, frame_arrays, orthonormality_error
from biggrasp.stage_times import StageTimes
from timing import wall_s

STAGES = ("pose checks", "poses in", "outputs", "field in", "kernel", "results out")
OUTPUTS = {"suction": (wp.int32, wp.vec3, float, wp.int32), "jaw": (wp.int32, wp.int32, float, float, wp.vec3, float, float)}


def old_host_path(name: str, field, poses: GraspPoses, device: str, stages: StageTimes) -> None:
    """The launcher's host work before this change, without its launch (module docstring)."""
    points, xs, ys, a = frame_arrays(poses.position, poses.rotation)
    stages.lap("pose checks")
    arrays = [wp.array(v, dtype=wp.vec3, device=device) for v in (points, xs, ys, a)]
    stages.lap("poses in")
    outputs = [wp.zeros(len(points), dtype=t, device=device) for t in OUTPUTS[name]]
    stages.lap("outputs")
    ny, nx = field.height.shape
    wall_x = field.wall_x if field.wall_x is not None else np.full((ny, max(nx - 1, 1)), np.nan, np.float32)
    wall_y = field.wall_y if field.wall_y is not None else np.full((max(ny - 1, 1), nx), np.nan, np.float32)
    copies = [wp.array(field.height, dtype=wp.float32, device=device), wp.array(field.owner, dtype=wp.int32, device=device),
              wp.array(np.ascontiguousarray(wall_x), dtype=wp.float32, device=device),
              wp.array(np.ascontiguousarray(wall_y), dtype=wp.float32, device=device)]
    stages.lap("field in")
    out = [o.numpy() for o in outputs]
    if name == "suction":
        _ = out[3] == 0  # `sealed` from the failure bits, as the old launcher did
    stages.lap("results out")
    del arrays, copies


def old_orthonormality_error(rotation: np.ndarray) -> float:
    """`GraspPoses`' orthonormality check before this change: the whole batched R^T R."""
    return float(np.abs(np.einsum("gji,gjk->gik", rotation, rotation) - np.eye(3)).max())


def compare(name: str, field, poses: GraspPoses, spec, device: str, launcher, assemble, repeats: int) -> list[str]:
    """Lines of the per-stage table of one gripper on one device: old and new path, medians over `repeats`."""
    launcher(field, poses.position[:8], poses.rotation[:8], spec, device)  # load the kernel
    old: list[dict[str, float]] = []
    new: list[dict[str, float]] = []
    whole: list[float] = []
    assembly: list[float] = []
    for _ in range(repeats):
        stages = StageTimes(device)
        old_host_path(name, field, poses, device, stages)
        old.append(stages.seconds)
        stages = StageTimes(device)
        result = launcher(field, poses.position, poses.rotation, spec, device, stages=stages)
        new.append(stages.seconds)
        wp.synchronize_device(device)
        whole.append(wall_s(lambda: launcher(field, poses.position, poses.rotation, spec, device)))
        assembly.append(wall_s(lambda: assemble(result, poses, spec)))
    ortho_old = wall_s(lambda: old_orthonormality_error(poses.rotation))
    ortho_new = wall_s(lambda: orthonormality_error(poses.rotation))

    def median(runs: list[dict[str, float]], stage: str) -> float | None:
        values = [r[stage] for r in runs if stage in r]
        return statistics.median(values) if values else None

    n = len(poses)
    lines = []
    host = {}
    for path, runs in (("old", old), ("new", new)):
        cells = [median(runs, s) for s in STAGES]
        host[path] = sum(c for s, c in zip(STAGES, cells) if c is not None and s != "kernel")
        shown = [("in kernel" if path == "new" and s == "pose checks" else "-") if c is None else f"{1000 * c:.1f}"
                 for s, c in zip(STAGES, cells)]
        lines.append(f"{name:>8} {path:>4} " + " ".join(f"{v:>11}" for v in shown) + f" {1000 * host[path]:11.1f}")
    kernel = median(new, "kernel") or 0.0
    call = statistics.median(whole)
    lines.append(f"{name:>8}: host work (all but the kernel) {1000 * host['old']:.1f} ms old, {1000 * host['new']:.1f} ms new: "
                 f"{host['old'] / host['new']:.1f}x less; kernel {1000 * kernel:.1f} ms; the new whole call (no stage waits) "
                 f"{1000 * call:.1f} ms = {n / call:,.0f} poses/s")
    lines.append(f"{name:>8}: then GraspResults (the contact model's evaluate: forces, wrench limits, extras) {1000 * statistics.median(assembly):.1f} ms; "
                 f"GraspPoses' orthonormality check of these poses {1000 * ortho_old:.1f} ms old (einsum), {1000 * ortho_new:.1f} ms new")
    return lines


def stage_header(n: int, device: str, repeats: int) -> str:
    return (f"# one whole call for {n:,} poses drawn from the first scene's, on {device}, ms (median of {repeats}; old = the host work "
            "before the kernel read its own poses, without a launch)\n"
            f"{'gripper':>8} {'path':>4} " + " ".join(f"{s:>11}" for s in STAGES) + f" {'host total':>11}")
