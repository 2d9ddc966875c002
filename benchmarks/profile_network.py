"""Where BIG-Net's time goes: torch.profiler over the training step and the batch-1 forward, per layer.

    python benchmarks/profile_network.py [--device cuda] [--batch 80] [--steps 5] [--gripper chameleon_dhef]
                                         [--decoders transposed|subpixel] [--dtype bfloat16|float16]

The training step is `bench_network.py`'s (the paper's loss on random 240 x 240 depth and labels, Adam; on CUDA
bf16 autocast (``--dtype float16``: float16, unscaled, for timing), channels-last, cuDNN autotuning); the forward
is the BatchNorm-folded network at batch 1 in that precision (float32 on the CPU), with cuDNN autotuning as the
CUDA-graph variants of `bench_network.py` are captured (their kernels are these, without the launch gaps). Each
module's forward is wrapped in a `record_function` range named by its path, so the table gives per step the
device time (CUDA kernels, each counted once as its launching operator's; CPU time on the CPU) inside each of
the network's top-level parts and each decoder's last layer (its 9 x 9 transposed conv, BatchNorm and leaky
ReLU), the loss, the optimizer and the backward (what the others leave: the autograd engine runs it outside
the ranges); then the costliest operators and, on CUDA, kernels. Shares are of the whole. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _ranges(model, names: list[str]):
    """Forward pre/post hooks that open and close a `record_function` range per named submodule."""
    import torch

    handles, open_ranges = [], {}
    for name, module in model.named_modules():
        if name not in names:
            continue

        def pre(mod, args, name=name):
            rf = torch.profiler.record_function(f"bignet::{name}")
            rf.__enter__()
            open_ranges[name] = rf

        def post(mod, args, out, name=name):
            open_ranges.pop(name).__exit__(None, None, None)

        handles += [module.register_forward_pre_hook(pre), module.register_forward_hook(post)]
    return handles


def _part_names(model) -> list[str]:
    """The encoder, trunk, each branch's blocks / decoder / heads, and each decoder's last layer."""
    names = ["encoder", "trunk"]
    for branch, module in model.branches.items():
        names += [f"branches.{branch}.blocks", f"branches.{branch}.decoder", f"branches.{branch}.heads",
                  f"branches.{branch}.decoder.{len(module.decoder) - 1}"]
    return [n for n in names if n in dict(model.named_modules())]


def _table(prof, device_type: str, total_label: str, steps: int) -> None:
    """Per step: the kernel time (CUDA) or CPU time inside each named range, the backward as what the
    forward, loss and optimizer ranges leave of the whole, and the costliest operators and (CUDA) kernels."""
    from torch.autograd import DeviceType

    events = prof.key_averages()
    cuda = device_type == "cuda"
    host = [e for e in events if e.device_type == DeviceType.CPU]
    named = lambda e: e.key.startswith(("bignet::", "step::"))  # noqa: E731 - the ranges this script opened
    if cuda:  # each kernel counted once, as self device time of the host op that launched it
        whole = sum(e.self_device_time_total for e in host)
        incl = lambda e: e.device_time_total  # noqa: E731
        own = lambda e: e.self_device_time_total  # noqa: E731
    else:
        whole = sum(e.self_cpu_time_total for e in host if not named(e) and not e.key.startswith("ProfilerStep"))
        incl = lambda e: e.cpu_time_total  # noqa: E731
        own = lambda e: e.self_cpu_time_total  # noqa: E731
    per = lambda us: us / 1e3 / steps  # noqa: E731 - microseconds in all steps -> ms per step
    print(f"\n{total_label}: {per(whole):.3f} ms of {'CUDA kernel' if cuda else 'CPU'} time per step")
    ranges = sorted((e for e in host if named(e)), key=incl, reverse=True)
    for e in ranges:
        print(f"  {e.key:48s} {per(incl(e)):9.3f} ms  {100 * incl(e) / whole:5.1f} %")
    parts = {e.key: incl(e) for e in ranges}
    if "step::backward" in parts:  # the autograd engine launches the backward from its own thread, outside the range
        rest = whole - sum(parts.get(k, 0) for k in ("step::forward", "step::loss", "step::optimizer"))
        print(f"  {'backward (the rest of the step)':48s} {per(rest):9.3f} ms  {100 * rest / whole:5.1f} %")
    print("  top operators (own time):")
    for e in sorted((e for e in host if not named(e) and not e.key.startswith("ProfilerStep")), key=own, reverse=True)[:12]:
        print(f"    {e.key[:70]:70s} {per(own(e)):9.3f} ms  {100 * own(e) / whole:5.1f} %  ({e.count // steps} a step)")
    if cuda:
        kernels = [e for e in events if e.device_type == DeviceType.CUDA and not named(e)]
        print("  top CUDA kernels:")
        for e in sorted(kernels, key=lambda e: e.device_time_total, reverse=True)[:12]:
            print(f"    {e.key[:90]:90s} {per(e.device_time_total):9.3f} ms  {100 * e.device_time_total / whole:5.1f} %  ({e.count // steps} a step)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch", type=int, default=None, help="training batch (default 80 on CUDA, 2 on the CPU)")
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--gripper", default="chameleon_dhef")
    parser.add_argument("--decoders", choices=("transposed", "subpixel"), default="transposed",
                        help="the decoders' stride-2 transposed convs as themselves or as a conv + pixel shuffle (biggrasp.network.subpixel)")
    parser.add_argument("--dtype", choices=("bfloat16", "float16"), default="bfloat16", help="CUDA: the autocast and inference precision")
    args = parser.parse_args()

    import torch
    from torch.profiler import ProfilerActivity, profile, record_function

    from biggrasp.network import bignet
    from biggrasp.network.inference import for_inference
    from biggrasp.network.losses import head_loss
    from biggrasp.network.subpixel import subpixel_decoders
    from biggrasp.network.train import cudnn_autotune
    from bench_network import random_training_batch

    device = torch.device(args.device)
    cuda = device.type == "cuda"
    batch = args.batch or (80 if cuda else 2)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    sync = torch.cuda.synchronize if cuda else (lambda: None)

    model = bignet(args.gripper, seed=0).to(device)
    if args.decoders != "transposed":
        model = subpixel_decoders(model, copy_model=False)
    if cuda:
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-4)
    data = random_training_batch(model.head, batch, device)
    half = getattr(torch, args.dtype)
    autocast = torch.autocast("cuda", dtype=half) if cuda else contextlib.nullcontext()  # timing only: float16 goes unscaled

    def step() -> None:
        with record_function("step::forward"), autocast:
            outputs, raw = model(data["depth"], with_raw=True)
        with record_function("step::loss"):
            loss, _ = head_loss(model.head, outputs, raw, data)
        with record_function("step::backward"):
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
        with record_function("step::optimizer"):
            optimizer.step()

    handles = _ranges(model, _part_names(model))
    with cudnn_autotune(cuda):
        for _ in range(3):
            step()
        sync()
        t0 = time.perf_counter()
        with profile(activities=activities) as prof:
            for _ in range(args.steps):
                step()
            sync()
        wall = time.perf_counter() - t0
    for h in handles:
        h.remove()
    print(f"BIG-Net ({args.gripper} head, {args.decoders} decoders) on {device}{' (' + torch.cuda.get_device_name(device) + ')' if cuda else ''}, torch {torch.__version__}")
    print(f"training: {args.steps} steps of batch {batch} in {wall:.3f} s under the profiler ({batch * args.steps / wall:.1f} images/s)")
    _table(prof, device.type, f"training step (batch {batch})", args.steps)

    net = for_inference(bignet(args.gripper, seed=0).to(device).eval(), device=device)
    if args.decoders != "transposed":
        net = subpixel_decoders(net, copy_model=False, fixed=True)
    dtype = half if cuda else torch.float32
    net = net.to(dtype)
    x = (0.7 + 0.05 * torch.rand(1, 1, 240, 240, generator=torch.Generator().manual_seed(1))).to(device, dtype).contiguous(memory_format=torch.channels_last)
    handles = _ranges(net, _part_names(net))
    with torch.no_grad(), cudnn_autotune(cuda):  # autotuned like the CUDA-graph variants, whose kernels these are
        for _ in range(3):
            net(x)
        sync()
        with profile(activities=activities) as prof:
            for _ in range(args.steps):
                with record_function("step::forward"):
                    net(x)
            sync()
    for h in handles:
        h.remove()
    _table(prof, device.type, f"batch-1 forward ({dtype}, folded)", args.steps)


if __name__ == "__main__":
    main()
