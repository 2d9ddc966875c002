"""BIG-Net speed: batch-1 latency at 240 x 240 and 480 x 480, and training images/s, on the CPU and, when
present, on CUDA. Nothing is asserted; every figure is measured in this run.

    python benchmarks/bench_network.py [--threads 2] [--repeats 15] [--gripper chameleon_dhef] [--json PATH]
                                       [--device cpu|cuda|all] [--train-batch N] [--data DIR]
                                       [--only latency|depth-to-pose|training] [--max-autotune] [--variants A,B]

Latency variants (the chameleon head, the paper's backbone, random weights with BatchNorm statistics
moved off their initial values):

* ``fp32 eager``      the training module in eval mode, NCHW tensors
* ``fp32 fused``      BatchNorm folded into the convs, channels-last (`biggrasp.network.inference`)
* ``bf16 fused``      the fused network with bfloat16 weights and input (AMX / tensor cores where present)
* ``bf16 compiled``   the same through ``torch.compile`` (inductor; CPU needs a C++ compiler)
* ``bf16 cuda graph`` CUDA only: ``torch.compile(mode="reduce-overhead")``, which replays CUDA graphs
* ``bf16 fused autotuned``, ``bf16 graph autotuned``  CUDA only: ``bf16 fused`` and ``bf16 cuda graph`` called
  with cuDNN autotuning on (the graph captured inside it, so it keeps its choice)
* ``bf16 fused subpixel`` ``bf16 fused`` with each decoder's last stride-2 transposed conv computed as one conv
  and a pixel shuffle (`biggrasp.network.subpixel`: the same sums in another order); ``bf16 graph subpixel``
  (CUDA) the same as an autotuned CUDA graph. Training is also timed with the sub-pixel decoders.
* ``fp16 fused``, ``fp16 graph autotuned``  CUDA only: ``bf16 fused`` and ``bf16 graph autotuned`` in float16
  (the shipped models' precision) instead of bfloat16; with ``--max-autotune`` also ``fp16 max-autotune``
  (``torch.compile(mode="max-autotune")``: inductor's own kernels where they beat cuDNN, in CUDA graphs)

Each latency is the median (and minimum) over ``--repeats`` calls after warm-up, the variants called in turn
(so that the load of a shared machine weighs on all alike), synchronising CUDA around every call. The target of the project: <= 150 ms on 2 CPU cores, <= 1 ms on one H100 (paper: 6.34 ms on an
RTX 2080 Ti). Training images/s: optimizer steps of the paper's loss on 240 x 240 batches of random depth
and labels (``--train-batch``, default 4 on the CPU and 80 on CUDA; CUDA in bf16 autocast, channels-last, eager and
compiled), after warm-up. Depth to pose: from the noisy depth of a built-in s1 scene to 5 ranked grasps
(`biggrasp.network.plan.plan_network`) with the fastest network variant that ran on the device (the lowest
median latency at 240 x 240; with ``--only depth-to-pose`` the variants are timed at that size to find it),
the network and the decoding (on the network's device) also timed apart, and the decoding beside its NumPy
reference (`depth_to_pose`); beside it, depth to pose through `biggrasp.network.graphed_plan.GraphedPlanner`
(on CUDA the eager ``bf16 fused`` network and the static-shape decoding captured in CUDA graphs; on the CPU
the fastest fused variant, uncaptured), with whether its grasps are those of the reference decoding of its
own maps and of `plan_network` with the same module, and which way it computed the top-layer mask (the
view has instance ids: on the device), beside a planner of the same module that takes the host's mask, and
which way it computed the depth-normal approach axes (on the device, copied back with the rows), beside a
planner of the same module that takes the host's approach. With ``--data DIR`` the benchmark also reads that dataset's scenes through
the DataLoader with 0, 2 and 8 workers, and through ``train --preload`` (the bulk read into tensors with 1, 2
and 8 threads, then batches gathered from them with the step's noise), and reports scenes/s of each (what
keeps a GPU fed; ``--loader-only`` skips the rest).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path


def _sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _latency(fn, x, device, repeats: int, warmup: int = 3) -> dict[str, float]:
    import torch

    with torch.no_grad():
        for _ in range(warmup):
            fn(x)
        _sync(device)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(x)
            _sync(device)
            times.append(time.perf_counter() - t0)
    return {"median_ms": 1e3 * statistics.median(times), "min_ms": 1e3 * min(times)}


def _model(gripper: str, device):
    import torch

    from biggrasp.network import bignet

    model = bignet(gripper, seed=0)
    model.train()
    with torch.no_grad():  # BatchNorm statistics of real-looking depth, not the initial 0 / 1
        for _ in range(3):
            model(0.7 + 0.05 * torch.rand(4, 1, 240, 240))
    return model.eval().to(device)


class autotuned:
    """`fn` called with cuDNN autotuning on (for that call only); its other attributes (a module's ``head``,
    ``parameters``) are `fn`'s, so that `biggrasp.network.plan.plan_network` takes it as the module."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, *args, **kwargs):
        from biggrasp.network.train import cudnn_autotune

        with cudnn_autotune(True):
            return self.fn(*args, **kwargs)

    def __getattr__(self, name: str):
        return getattr(self.fn, name)


def latency_rows(gripper: str, device, repeats: int, sizes: tuple[int, ...] = (240, 480), max_autotune: bool = False,
                 only: set[str] | None = None) -> tuple[list[dict], dict[str, object]]:
    """The latency rows at `sizes`, and the variants that ran at 240 x 240 (name -> module, or a compiled or
    autotuned wrapper of one), for the depth-to-pose figures to reuse (compiling a CUDA graph variant again
    would take another minute)."""
    import torch

    from biggrasp.network.inference import for_inference
    from biggrasp.network.subpixel import subpixel_decoders

    model = _model(gripper, device)
    at_240: dict[str, object] = {}
    fused = for_inference(model, device=device)
    fused_bf16 = for_inference(model, device=device).to(torch.bfloat16)

    def subpixel_bf16():  # the fused network with its decoders' transposed convs as conv + pixel shuffle
        return subpixel_decoders(for_inference(model, device=device), copy_model=False, fixed=True).to(torch.bfloat16)

    rows = []
    for size in sizes:
        # compiled variants are built per size with static shapes: one compiled function called at a second
        # size recompiled with dynamic shapes, and torch 2.11's inductor failed an assertion doing so (H100)
        variants = [("fp32 eager", model, torch.float32, False), ("fp32 fused", fused, torch.float32, True), ("bf16 fused", fused_bf16, torch.bfloat16, True),
                    ("bf16 fused subpixel", subpixel_bf16(), torch.bfloat16, True)]
        try:
            variants.append(("bf16 compiled", torch.compile(fused_bf16, dynamic=False), torch.bfloat16, True))
        except Exception as err:  # noqa: BLE001 - reported, the other variants still run
            print(f"torch.compile unavailable: {err}", file=sys.stderr)
        if device.type == "cuda":
            variants.append(("bf16 cuda graph", torch.compile(for_inference(model, device=device).to(torch.bfloat16), mode="reduce-overhead", dynamic=False),
                             torch.bfloat16, True))
            # the same with cuDNN autotuning (`biggrasp train` turns it on); captured inside it, so the graph keeps its choice
            variants.append(("bf16 fused autotuned", autotuned(fused_bf16), torch.bfloat16, True))
            variants.append(("bf16 graph autotuned", autotuned(torch.compile(for_inference(model, device=device).to(torch.bfloat16), mode="reduce-overhead",
                                                                            dynamic=False)), torch.bfloat16, True))
            variants.append(("bf16 graph subpixel", autotuned(torch.compile(subpixel_bf16(), mode="reduce-overhead", dynamic=False)), torch.bfloat16, True))
            # float16 (the shipped models' storage precision): cuDNN's 9 x 9 transposed conv is faster in it than in bf16
            fused_fp16 = for_inference(model, device=device).to(torch.float16)
            variants.append(("fp16 fused", fused_fp16, torch.float16, True))
            variants.append(("fp16 graph autotuned", autotuned(torch.compile(for_inference(model, device=device).to(torch.float16), mode="reduce-overhead",
                                                                            dynamic=False)), torch.float16, True))
            if max_autotune:  # inductor times its own Triton kernels against cuDNN per layer (minutes of compiling)
                variants.append(("fp16 max-autotune", autotuned(torch.compile(for_inference(model, device=device).to(torch.float16), mode="max-autotune",
                                                                             dynamic=False)), torch.float16, True))
        variants = [v for v in variants if only is None or v[0] in only]
        x = (0.7 + 0.05 * torch.rand(1, 1, size, size)).to(device)
        inputs, usable, errors = {}, [], {}
        for name, fn, dtype, channels_last in variants:
            xin = x.to(dtype)
            inputs[name] = xin.contiguous(memory_format=torch.channels_last) if channels_last else xin
            try:
                _latency(fn, inputs[name], device, repeats=1, warmup=3)  # warm-up (and compilation)
                usable.append((name, fn))
                if size == 240:
                    at_240[name] = fn
            except Exception as err:  # noqa: BLE001 - e.g. inductor without a working compiler
                errors[name] = f"{type(err).__name__}: {str(err).splitlines()[0][:120]}"
        times: dict[str, list[float]] = {name: [] for name, _ in usable}
        for _ in range(repeats):  # interleaved, so that a shared machine's load changes hit every variant alike
            for name, fn in usable:
                times[name].append(_latency(fn, inputs[name], device, repeats=1, warmup=0)["median_ms"])
        base = statistics.median(times["fp32 eager"]) if "fp32 eager" in times else None
        for name, _, _, _ in variants:
            if name in errors:
                rows.append({"device": str(device), "size": size, "variant": name, "error": errors[name]})
                continue
            median, best = statistics.median(times[name]), min(times[name])
            rows.append({"device": str(device), "size": size, "variant": name, "median_ms": median, "min_ms": best,
                         "speedup_vs_eager": base / median if base else None})
            print(f"  {device} {size} px {name:16s} median {median:9.2f} ms  min {best:9.2f} ms", file=sys.stderr)
    return rows, at_240


def _fastest(rows: list[dict], variants: dict[str, object], device) -> tuple[str, object]:
    """The variant with the lowest median latency at 240 x 240 on `device` among those that ran (the training
    module in eval mode, "fp32 eager", only when nothing else did)."""
    timed = [r for r in rows if r["device"] == str(device) and r["size"] == 240 and "error" not in r and r["variant"] in variants]
    fused = [r for r in timed if r["variant"] != "fp32 eager"] or timed
    best = min(fused, key=lambda r: r["median_ms"])["variant"]
    return best, variants[best]


def depth_to_pose(gripper: str, device, repeats: int, rows: list[dict], variants: dict[str, object], approach: str | None = None) -> list[dict]:
    """Milliseconds from a 240 x 240 depth image (a built-in s1 scene, rendered once, with the camera's noise)
    to 5 ranked grasp poses, with the fastest network variant of `latency_rows` on `device`:

    * ``network``: depth to the maps on the device (the input's copy, the network; synchronised);
    * ``decode``: those maps to the poses as `plan_network` decodes them (`biggrasp.network.plan.decode`: the
      top-layer mask on the host, the smoothing, peaks and ranking on the device, the best candidates copied
      back, posed in the four frames);
    * ``decode, NumPy reference``: the decoding before it ran on the device, timed beside it: the maps copied
      to the host, then `biggrasp.grasp_picking_reference` (SciPy) and the same top-layer mask and posing;
    * ``depth to pose``: `plan_network` itself, depth to poses in one call (on a GPU the host's top-layer
      mask runs while the network computes, so this may be less than network + decode);
    * ``graphed``: `GraphedPlanner.plan`, depth to poses in one call, its network ``bf16 fused`` on CUDA
      (an eager module is what it captures; ``bf16 fused subpixel`` or ``fp16 fused`` where that one's CUDA graph
      was the fastest) and on the CPU the fastest variant when that is a module; the view has instance ids, so
      its top-layer mask is computed on the device (the planner's `top_layer_path`, reported);
    * ``graphed, host mask``: the same with a second planner of the same module whose one id slot holds none of
      the view's ids, so that it takes the host's top-layer mask (as every call did before the device's);
    * ``graphed, host approach``: with the depth-normal approach, a third planner of the same module whose static
      window (1 px: built for a nearest depth of 1 km) every candidate overflows, so that each call takes the
      host's `depth_approach` after the copy back (the device's approach step still runs, its result unused);
      the planners' `approach_path` is reported (``device``: the axes came back with the rows);
    * ``graphed steps``: `GraphedPlanner.replay`, its steps alone on the last call's inputs (the network, the
      top-layer mask where the device computed it, the decoding, the depth-normal approach where it ran), then the wait for them (on CUDA the graphs'
      device time and their launch); ``graphed steps, host mask`` the same of the second planner (no top-layer
      step: the difference is the device's mask);
    * ``host top-layer mask``, ``host approach``: two of the host's steps in a call, alone: the top-layer mask
      of the view and, for the depth-normal approach, `depth_approach` at the 5 grasps' pixels.

    The eleven are called in turn every repeat, so a shared machine's load weighs on all alike; the medians and
    minima are reported, and whether the decodings gave the same grasps: the device decoding, the reference
    and plan_network the same pixels; the graphed planner the same pixels, scores, step and holds values and
    poses (points to 1e-12; directions to 1e-12, or 1e-6 with the depth-normal approach, whose device axes are
    float32 within float32 rounding of the host's) as the reference decoding of its own maps and as
    plan_network with its module."""
    import numpy as np
    import torch

    from biggrasp import grasp_picking_reference
    from biggrasp.errors import NetworkError
    from biggrasp.layers import top_layer_mask
    from biggrasp.network.bignet import BigNet
    from biggrasp.network.graphed_plan import GraphedPlanner
    from biggrasp.network.plan import approached_grasps, decode, network_outputs, plan_network, planned_grasps
    from biggrasp.render.depth_normals import ApproachConfig
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.robots.iiwa14 import RobotPlacement

    pipeline = ScenePipeline(PipelineConfig.parse({"settle": {"engine": "none"}}), load_registry())
    view = pipeline.render(pipeline.scene(0))
    depth = pipeline.noisy_depth(view, 0)
    base = RobotPlacement().base_T()
    name, net = _fastest(rows, variants, device)  # a module, or torch.compile's wrapper of one (its .head, its parameters)
    decoding = net.head.decoding.with_updates(max_grasps=5)
    along = ApproachConfig(source=approach)  # plan_network's and the graphed planner's approach (None: the planners' default)

    def maps_on_device():
        maps = network_outputs(net, depth)
        _sync(device)
        return maps

    def new(maps):
        return decode(maps, view.mask, view, decoding, base, 5)

    def old_ranked(maps):
        host = {k: v.cpu().numpy() if isinstance(v, torch.Tensor) else v for k, v in maps.items()}
        preferred = top_layer_mask(view) if decoding.prefer_top_layer else None
        return grasp_picking_reference.pick_grasps(host, view.mask, view, decoding, preferred, extra_maps=("step",))

    def old(maps):
        return planned_grasps(old_ranked(maps), view, decoding, base)

    graphed_name = name if isinstance(net, BigNet) else "bf16 fused"
    graph_ms = {r["variant"]: r["median_ms"] for r in rows if r["device"] == str(device) and r["size"] == 240 and "error" not in r}
    # the eager module whose CUDA graph was the fastest (the graphed planner captures its own graphs of it)
    graph_of = {"bf16 graph autotuned": "bf16 fused", "bf16 graph subpixel": "bf16 fused subpixel", "fp16 graph autotuned": "fp16 fused"}
    timed_graphs = [g for g in graph_of if g in graph_ms and graph_of[g] in variants]
    if timed_graphs:
        graphed_name = graph_of[min(timed_graphs, key=graph_ms.__getitem__)]
    planner, host_planner, host_approach_planner, one_stream_planner, graphed_error = None, None, None, None, None
    try:
        planner = GraphedPlanner(variants[graphed_name], view.shape, top=5, camera=view.camera)  # captured here, on CUDA
        host_planner = GraphedPlanner(variants[graphed_name], view.shape, top=5, id_slots=1, camera=view.camera)  # ids >= 1: the host's mask
        # a 1 px window: every candidate overflows it, so the host computes the depth-normal axes
        host_approach_planner = GraphedPlanner(variants[graphed_name], view.shape, top=5, camera=view.camera, nearest_depth_m=1000.0)
        if device.type == "cuda":  # the network's graph with its head branches one after another on one stream
            one_stream_planner = GraphedPlanner(variants[graphed_name], view.shape, top=5, camera=view.camera, branch_streams=False)
    except (KeyError, NetworkError) as err:  # reported in the row; the other figures still print
        graphed_error = f"{type(err).__name__}: {str(err).splitlines()[0][:160]}"
        print(f"  {device} graphed planner ({graphed_name}) failed: {graphed_error}", file=sys.stderr)

    def graphed_call():
        return planner.plan(view, base, depth=depth, approach=along) if planner is not None else None

    def graphed_host_call():
        return host_planner.plan(view, base, depth=depth, approach=along) if host_planner is not None else None

    def graphed_host_approach_call():
        return host_approach_planner.plan(view, base, depth=depth, approach=along) if host_approach_planner is not None else None

    def graphed_one_stream_call():
        return one_stream_planner.plan(view, base, depth=depth, approach=along) if one_stream_planner is not None else None

    def graphed_steps(p):  # the device's share of a call of planner p: its steps replayed, then the wait for them
        if p is not None:
            p.replay()
            _sync(device)

    from biggrasp.network.plan import TABLE_TOLERANCE_M
    from biggrasp.render.depth_normals import depth_approach

    def host_mask():  # the host's share of a call: the top-layer mask ...
        return top_layer_mask(view) if decoding.prefer_top_layer else None

    def host_approach(grasps):  # ... and the depth-normal approach at the grasps' pixels
        if along.resolve(decoding) == "depth" and grasps:
            depth_approach(depth, view.camera, np.array([g.pixel for g in grasps]), along.radius_m, along.max_tilt_rad, min_height_m=TABLE_TOLERANCE_M)

    times: dict[str, list[float]] = {"network": [], "decode": [], "decode, NumPy reference": [], "depth to pose": [], "graphed": [],
                                     "graphed, host mask": [], "graphed, host approach": [], "graphed steps": [], "graphed steps, host mask": [], "host top-layer mask": [], "host approach": [],
                                     "graphed, one stream": []}
    with torch.no_grad():
        for _ in range(3):  # warm-up
            maps = maps_on_device()
            new(maps), old(maps), plan_network(net, view, base, top=5, depth=depth, approach=along), graphed_call(), graphed_host_call(), graphed_host_approach_call(), graphed_steps(planner), graphed_steps(host_planner)
            graphed_one_stream_call()
        for _ in range(repeats):
            t0 = time.perf_counter()
            maps = maps_on_device()
            t1 = time.perf_counter()
            grasps = new(maps)
            t2 = time.perf_counter()
            reference = old(maps)
            t3 = time.perf_counter()
            whole = plan_network(net, view, base, top=5, depth=depth, approach=along)
            t4 = time.perf_counter()
            graphed = graphed_call()
            t5 = time.perf_counter()
            graphed_host = graphed_host_call()
            t6 = time.perf_counter()
            graphed_host_approach = graphed_host_approach_call()
            t6a = time.perf_counter()
            graphed_steps(planner)
            t7 = time.perf_counter()
            graphed_steps(host_planner)
            t8 = time.perf_counter()
            host_mask()
            t9 = time.perf_counter()
            host_approach(grasps)
            t10 = time.perf_counter()
            graphed_one_stream = graphed_one_stream_call()
            t11 = time.perf_counter()
            for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t6a - t6, t7 - t6a, t8 - t7, t9 - t8, t10 - t9, t11 - t10)):
                times[key].append(1e3 * dt)
    same = [g.pixel for g in grasps] == [g.pixel for g in reference] == [g.pixel for g in whole]
    row = {"device": str(device), "network_variant": name, "grasps": len(grasps), "foreground_px": int(view.mask.sum()),
           "same_grasps_as_reference": same, "repeats": repeats, "graphed_variant": graphed_name, "graphed_error": graphed_error,
           "approach": along.resolve(decoding)}
    if one_stream_planner is None:
        del times["graphed, one stream"]
    if planner is None:
        del times["graphed"], times["graphed, host mask"], times["graphed, host approach"], times["graphed steps"], times["graphed steps, host mask"]
    else:
        row["graphed_captured"] = planner.captured
        row["graphed_grasps"] = len(graphed)
        row["graphed_top_layer_path"], row["graphed_host_mask_top_layer_path"] = planner.top_layer_path, host_planner.top_layer_path
        tol = 1e-6 if row["approach"] == "depth" else 1e-12  # directions: the device's float32 axes vs the host's
        row["graphed_host_mask_same_grasps"] = _same_grasps(graphed_host, graphed)
        row["graphed_approach_path"], row["graphed_host_approach_path"] = planner.approach_path, host_approach_planner.approach_path
        row["graphed_approach_half_px"] = planner.approach_half_px
        row["graphed_host_approach_same_grasps"] = _same_grasps(graphed_host_approach, graphed, tol)
        row["graphed_branch_streams"] = planner.branch_streams
        if one_stream_planner is not None:
            row["graphed_one_stream_same_grasps"] = _same_grasps(graphed_one_stream, graphed)
        # the reference decoding of the planner's own maps (of the last call's depth, the benchmark's one image)
        row["graphed_same_as_reference"] = _same_grasps(graphed, approached_grasps(old_ranked(planner.maps()), view, depth, decoding, base, along), tol)
        with torch.no_grad():
            row["graphed_same_as_plan_network"] = _same_grasps(graphed, plan_network(variants[graphed_name], view, base, top=5, depth=depth, approach=along), tol)
            # where not, whether the network gave other maps (cuDNN may choose a nondeterministic algorithm)
            eager_maps = {k: v.cpu().numpy() for k, v in network_outputs(variants[graphed_name], depth).items()}
        row["graphed_maps_equal_eager"] = all(np.array_equal(v, eager_maps[k]) for k, v in planner.maps().items())
    for key, values in times.items():
        slug = key.replace(", NumPy reference", "_reference").replace(",", "").replace(" ", "_")
        row[f"{slug}_ms"], row[f"{slug}_min_ms"] = statistics.median(values), min(values)
    row["decode_speedup_vs_reference"] = row["decode_reference_ms"] / row["decode_ms"]
    if planner is not None:
        row["graphed_speedup_vs_depth_to_pose"] = row["depth_to_pose_ms"] / row["graphed_ms"]
        row["graphed_speedup_vs_host_mask"] = row["graphed_host_mask_ms"] / row["graphed_ms"]
        row["graphed_speedup_vs_host_approach"] = row["graphed_host_approach_ms"] / row["graphed_ms"]
        if one_stream_planner is not None:
            row["graphed_speedup_vs_one_stream"] = row["graphed_one_stream_ms"] / row["graphed_ms"]
    print(f"  {device} depth to pose ({name}): {row['depth_to_pose_ms']:.2f} ms; network {row['network_ms']:.2f} ms, decode {row['decode_ms']:.2f} ms "
          f"(NumPy reference {row['decode_reference_ms']:.2f} ms)", file=sys.stderr)
    return [row]


def _same_grasps(got, expected, direction_atol: float = 1e-12) -> bool:
    """Whether two lists of `PlannedGrasp`s are the same grasps: pixels, quality, score, step and holds equal,
    points in every frame within 1e-12, directions within `direction_atol` (1e-6 where one side's depth-normal
    axes came from the device: float32 axes within float32 rounding of the host's)."""
    import numpy as np

    if [g.pixel for g in got] != [e.pixel for e in expected]:
        return False
    frames = ("point_world", "direction_world", "point_camera", "direction_camera", "point_robot", "direction_robot")
    return all((g.quality, g.score, g.step_m, g.holds) == (e.quality, e.score, e.step_m, e.holds)
               and all(np.allclose(getattr(g, f), getattr(e, f), rtol=0, atol=direction_atol if f.startswith("direction") else 1e-12) for f in frames)
               for g, e in zip(got, expected))


def random_training_batch(head, batch: int, device) -> dict:
    """A seeded batch of `batch` random 240 x 240 depth images (0.70-0.75 m), a random mask and random labels of
    every output of `head`, on `device` (depth channels-last on CUDA)."""
    import torch

    g = torch.Generator().manual_seed(0)
    data = {"depth": 0.7 + 0.05 * torch.rand(batch, 1, 240, 240, generator=g), "mask": torch.rand(batch, 240, 240, generator=g) > 0.5}
    for o in head.outputs:
        shape = (batch, 240, 240) if o.channels == 1 else (batch, o.channels, 240, 240)
        data[o.map] = torch.rand(shape, generator=g) * o.scale
    data = {k: v.to(device) for k, v in data.items()}
    if device.type == "cuda":
        data["depth"] = data["depth"].contiguous(memory_format=torch.channels_last)
    return data


def training_rate(gripper: str, device, batch: int, steps: int, compiled: bool, autotune: bool = False, subpixel: bool = False) -> dict:
    import torch

    from biggrasp.network import bignet
    from biggrasp.network.losses import head_loss
    from biggrasp.network.subpixel import subpixel_decoders
    from biggrasp.network.train import cudnn_autotune

    model = bignet(gripper, seed=0).to(device)
    if subpixel:
        model = subpixel_decoders(model, copy_model=False)
    cuda = device.type == "cuda"
    if cuda:
        model = model.to(memory_format=torch.channels_last)
    forward = torch.compile(model) if compiled else model
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-4)
    batch_data = random_training_batch(model.head, batch, device)

    def step() -> None:
        ctx = torch.autocast("cuda", dtype=torch.bfloat16) if cuda else torch.autocast("cpu", enabled=False)
        with ctx:
            outputs, raw = forward(batch_data["depth"], with_raw=True)
        loss, _ = head_loss(model.head, outputs, raw, batch_data)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    with cudnn_autotune(autotune):
        for _ in range(3):
            step()
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        _sync(device)
        elapsed = time.perf_counter() - t0
    precision = (("bf16 autocast, channels-last" if cuda else "fp32") + (", compiled" if compiled else ", eager") + (", cuDNN autotuned" if autotune else "")
                 + (", sub-pixel decoders" if subpixel else ""))
    return {"device": str(device), "batch": batch, "steps": steps, "seconds": elapsed, "images_per_s": batch * steps / elapsed, "precision": precision}


def loader_rates(data: Path, gripper: str, scenes: int, batch: int, device) -> list[dict]:
    """Scenes/s of each way `biggrasp train` can read `data`'s training scenes, on the same scenes:
    the DataLoader over `GraspDataset` with 0, 2 and 8 worker processes (batches of `batch`), and
    `--preload`: the bulk read (shard files, only the arrays training uses) into tensors on `device`,
    then building batches from them (a gather and the step's depth noise on `device`)."""
    import torch

    from biggrasp.data.layout import read_layout
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network.data import dataset_head, epoch_batches, make_loader
    from biggrasp.network.preload import add_noise, preload_splits, step_noise
    from biggrasp.plugin_manager import load_registry

    head, _, _ = dataset_head(data, gripper, load_registry())
    maps = [o.map for o in head.outputs]
    ds = GraspDataset(data, gripper, maps=maps)
    n = min(scenes, len(ds))
    layout = read_layout(data)
    image = [layout.height, layout.width]
    batches = [list(range(i, min(i + batch, n))) for i in range(0, n, batch)]
    rows = []
    for workers in (0, 2, 8):
        t0 = time.perf_counter()
        count = sum(len(b["depth"]) for b in make_loader(ds, batches, workers=workers))
        elapsed = time.perf_counter() - t0
        rows.append({"path": f"DataLoader, {workers} workers", "scenes": count, "seconds": elapsed, "scenes_per_s": count / elapsed, "image": image})
        print(f"  loader: DataLoader {workers} workers: {count / elapsed:.1f} scenes/s", file=sys.stderr)
    clean = GraspDataset(data, gripper, maps=maps, noise_sigma_m=0.0)
    for threads in (1, 2, 8):
        t0 = time.perf_counter()
        loaded = preload_splits(data, gripper, maps, {"train": clean.scene_indices[:n]}, device, threads=threads)["train"]
        _sync(device)
        elapsed = time.perf_counter() - t0
        rows.append({"path": f"--preload read, {threads} threads", "scenes": n, "seconds": elapsed, "scenes_per_s": n / elapsed, "image": image,
                     "bytes": loaded.nbytes, "device": str(device)})
        print(f"  loader: preload read {threads} threads: {n / elapsed:.1f} scenes/s", file=sys.stderr)
    order = epoch_batches(n, batch, seed=0, epoch=0)
    threads_before = torch.get_num_threads()
    # 1 torch thread as a DataLoader worker has, and the benchmark's --threads: on a loaded shared CPU the
    # second thread's waits can make these memory-bound gathers slower, not faster
    for threads in sorted({1, threads_before}):
        torch.set_num_threads(threads)
        t0 = time.perf_counter()
        count = 0
        for step, b in enumerate(order * 3):
            out = loaded.batch(b, device)
            out["depth"] = add_noise(out["depth"], step_noise(out["depth"].shape, ds.sigma_m, seed=0, epoch=0, step=step, device=device))
            count += len(b)
        _sync(device)
        elapsed = time.perf_counter() - t0
        rows.append({"path": f"--preload batches of {batch}, {threads} torch thread{'s' if threads > 1 else ''}", "scenes": count, "seconds": elapsed,
                     "scenes_per_s": count / elapsed, "image": image, "device": str(device)})
        print(f"  loader: preload batches, {threads} threads: {count / elapsed:.1f} scenes/s", file=sys.stderr)
    torch.set_num_threads(threads_before)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2, help="CPU threads of torch (default 2: the project's CPU target)")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--gripper", default="chameleon_dhef")
    parser.add_argument("--device", default="all", help="cpu, cuda or all (cpu, and cuda when present)")
    parser.add_argument("--train-batch", type=int, default=None)
    parser.add_argument("--train-steps", type=int, default=None)
    parser.add_argument("--data", type=Path, default=None, help="a dataset whose loading speed to measure")
    parser.add_argument("--loader-scenes", type=int, default=256)
    parser.add_argument("--loader-batch", type=int, default=16, help="scenes per batch of the loader figures (the paper trains with 80)")
    parser.add_argument("--loader-only", action="store_true", help="with --data: only the loader figures")
    parser.add_argument("--only", choices=("latency", "depth-to-pose", "training"), default=None, help="one section of the figures")
    parser.add_argument("--approach", choices=("network", "depth"), default=None,
                        help="depth to pose: the approach of plan_network and the graphed planner (default: the planners' own, the depth normal for the chameleon)")
    parser.add_argument("--max-autotune", action="store_true", help="CUDA: also time torch.compile(mode='max-autotune') in float16 (slow to compile)")
    parser.add_argument("--variants", default=None, help="comma-separated latency variants to time (default: all)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    devices = []
    if args.device in ("cpu", "all"):
        devices.append(torch.device("cpu"))
    if args.device in ("cuda", "all") and torch.cuda.is_available():
        devices.append(torch.device("cuda"))
    report = {"machine": {"platform": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(), "torch_threads": args.threads,
                          "torch": torch.__version__, "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None},
              "latency": [], "depth_to_pose": [], "training": [], "loader": []}
    for device in ([] if args.loader_only else devices):
        if args.only in (None, "latency", "depth-to-pose"):
            # depth to pose runs the fastest variant at 240 x 240: with --only depth-to-pose the variants are
            # timed at that size alone to find it, and those rows are not reported
            rows, variants = latency_rows(args.gripper, device, args.repeats, (240, 480) if args.only != "depth-to-pose" else (240,), args.max_autotune,
                                          None if args.variants is None else {v.strip() for v in args.variants.split(",")})
            if args.only != "depth-to-pose":
                report["latency"] += rows
        if args.only in (None, "depth-to-pose"):
            report["depth_to_pose"] += depth_to_pose(args.gripper, device, args.repeats, rows, variants, args.approach)
        if args.only not in (None, "training"):
            continue
        cuda = device.type == "cuda"
        batch = args.train_batch or (80 if cuda else 4)
        steps = args.train_steps or (20 if cuda else 3)
        # `biggrasp train`'s step (uncompiled; on CUDA cuDNN-autotuned) and on CUDA also without autotuning and
        # compiled: each reported alone when it fails (torch 2.11's inductor failed compiling the step on an H100)
        for compiled, autotune, subpixel in (((False, False, False), (False, True, False), (False, True, True), (True, True, False)) if cuda
                                             else ((False, False, False), (False, False, True))):
            try:
                report["training"].append(training_rate(args.gripper, device, batch, steps, compiled, autotune, subpixel))
            except Exception as err:  # noqa: BLE001 - reported, the other figures still print
                report["training"].append({"device": str(device), "batch": batch, "compiled": compiled, "autotune": autotune,
                                           "error": f"{type(err).__name__}: {str(err).splitlines()[0][:160] if str(err) else ''}"})
                print(f"  {device} training (compiled {compiled}, autotune {autotune}) failed: {report['training'][-1]['error']}", file=sys.stderr)
                continue
            print(f"  {device} training: {report['training'][-1]['images_per_s']:.2f} images/s (batch {batch}, {report['training'][-1]['precision']})", file=sys.stderr)
    if args.data is not None:
        loader_device = torch.device("cuda") if args.device in ("cuda", "all") and torch.cuda.is_available() else torch.device("cpu")
        report["loader"] = loader_rates(args.data, args.gripper, args.loader_scenes, args.loader_batch, loader_device)

    print(f"\nBIG-Net ({args.gripper} head), torch {torch.__version__}, {args.threads} CPU threads; {report['machine']['cuda'] or 'no CUDA'}")
    print(f"{'device':8s} {'size':>5s} {'variant':16s} {'median ms':>10s} {'min ms':>10s} {'x eager':>8s}")
    for r in report["latency"]:
        if "error" in r:
            print(f"{r['device']:8s} {r['size']:5d} {r['variant']:16s} {r['error']}")
        else:
            print(f"{r['device']:8s} {r['size']:5d} {r['variant']:16s} {r['median_ms']:10.2f} {r['min_ms']:10.2f} {r['speedup_vs_eager']:8.2f}")
    for r in report["depth_to_pose"]:
        print(f"depth to pose {r['device']} ({r['network_variant']}, 240 x 240, {r['grasps']} grasps, approach {r['approach']}, median / min of {r['repeats']}): "
              f"{r['depth_to_pose_ms']:.2f} / {r['depth_to_pose_min_ms']:.2f} ms; network {r['network_ms']:.2f} / {r['network_min_ms']:.2f} ms, "
              f"decode {r['decode_ms']:.2f} / {r['decode_min_ms']:.2f} ms")
        print(f"decode {r['device']}: on the device {r['decode_ms']:.2f} ms, NumPy reference {r['decode_reference_ms']:.2f} ms: "
              f"reference / device {r['decode_speedup_vs_reference']:.2f}x; same grasps: {'yes' if r['same_grasps_as_reference'] else 'NO'}")
        yes = lambda b: "yes" if b else "NO"  # noqa: E731
        if r["graphed_error"] is not None:
            print(f"depth to pose {r['device']}, graphed planner ({r['graphed_variant']}): {r['graphed_error']}")
        else:
            how = "in CUDA graphs" if r["graphed_captured"] else "uncaptured"
            print(f"depth to pose {r['device']}, graphed planner ({r['graphed_variant']} {how}, {r['graphed_grasps']} grasps, top-layer mask: "
                  f"{r['graphed_top_layer_path']}): "
                  f"{r['graphed_ms']:.2f} / {r['graphed_min_ms']:.2f} ms beside plan_network {r['depth_to_pose_ms']:.2f} / {r['depth_to_pose_min_ms']:.2f} ms "
                  f"({r['network_variant']}): plan_network / graphed {r['graphed_speedup_vs_depth_to_pose']:.2f}x; "
                  f"same grasps: {yes(r['graphed_same_as_reference'])} (reference decoding of its maps), "
                  f"{yes(r['graphed_same_as_plan_network'])} (plan_network, {r['graphed_variant']}; maps bit-equal to its eager call's: "
                  f"{yes(r['graphed_maps_equal_eager'])})")
            print(f"depth to pose {r['device']}, graphed planner, top-layer mask {r['graphed_top_layer_path']} vs {r['graphed_host_mask_top_layer_path']}: "
                  f"{r['graphed_ms']:.2f} / {r['graphed_min_ms']:.2f} ms vs {r['graphed_host_mask_ms']:.2f} / {r['graphed_host_mask_min_ms']:.2f} ms: "
                  f"host mask / {r['graphed_top_layer_path']} mask {r['graphed_speedup_vs_host_mask']:.2f}x; same grasps: {yes(r['graphed_host_mask_same_grasps'])}")
            print(f"depth to pose {r['device']}, graphed planner, approach ({r['approach']}) path {r['graphed_approach_path']} "
                  f"(static window {r['graphed_approach_half_px']} px each side) vs {r['graphed_host_approach_path']}: "
                  f"{r['graphed_ms']:.2f} / {r['graphed_min_ms']:.2f} ms vs {r['graphed_host_approach_ms']:.2f} / {r['graphed_host_approach_min_ms']:.2f} ms: "
                  f"host approach / {r['graphed_approach_path']} {r['graphed_speedup_vs_host_approach']:.2f}x; "
                  f"same grasps: {yes(r['graphed_host_approach_same_grasps'])}")
            if "graphed_one_stream_ms" in r:
                print(f"depth to pose {r['device']}, graphed planner, head branches on their own streams vs one stream: "
                      f"{r['graphed_ms']:.2f} / {r['graphed_min_ms']:.2f} ms vs {r['graphed_one_stream_ms']:.2f} / {r['graphed_one_stream_min_ms']:.2f} ms: "
                      f"one stream / branch streams {r['graphed_speedup_vs_one_stream']:.2f}x; same grasps: {yes(r['graphed_one_stream_same_grasps'])}")
            print(f"depth to pose {r['device']}, graphed planner: its steps replayed alone {r['graphed_steps_ms']:.2f} / {r['graphed_steps_min_ms']:.2f} ms "
                  f"(top-layer mask {r['graphed_top_layer_path']}; {r['graphed_steps_host_mask_ms']:.2f} / {r['graphed_steps_host_mask_min_ms']:.2f} ms "
                  f"without its step) "
                  f"(the rest of a call is the copies and the host's work: the host's top-layer mask {r['host_top-layer_mask_ms']:.2f} ms "
                  f"where it is the host's, approach {r['host_approach_ms']:.2f} ms ({r['approach']}), and posing)")
    for r in report["training"]:
        if "error" in r:
            print(f"training {r['device']}: compiled {r['compiled']}: {r['error']}")
        else:
            print(f"training {r['device']}: {r['images_per_s']:.2f} images/s at 240 x 240, batch {r['batch']}, {r['precision']}")
    for r in report["loader"]:
        print(f"loader: {r['path']:42s} {r['scenes_per_s']:9.1f} scenes/s ({r['scenes']} scenes of {r['image'][0]} x {r['image'][1]} px)")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
