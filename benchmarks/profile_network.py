"""Where BIG-Net's time goes: torch.profiler over the training step and the batch-1 forward, per layer.

    python benchmarks/profile_network.py [--device cuda] [--batch 80] [--steps 5] [--gripper chameleon_dhef]

The training step is `bench_network.py`'s (the paper's loss on random 240 x 240 depth and labels, Adam; on CUDA
bf16 autocast, channels-last, cuDNN autotuning); the forward is the BatchNorm-folded bf16 network at batch 1
(float32 on the CPU). Each module's forward is wrapped in a `record_function` range named by its path, so the
table gives the device time (CUDA kernels; CPU time on the CPU) spent inside each of the network's top-level
parts, the decoders' last transposed convolutions on their own, and the backward and optimizer as a whole;
then the ten most expensive operators. Shares are of the profiled steps' total. Nothing is asserted.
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


def _table(prof, device_type: str, total_label: str) -> None:
    events = prof.key_averages()
    attr = "device_time_total" if device_type == "cuda" else "cpu_time_total"

    def t(e) -> float:
        return float(getattr(e, attr, 0.0) or getattr(e, "cuda_time_total", 0.0) or 0.0)

    ranges = [e for e in events if e.key.startswith("bignet::") or e.key.startswith("step::")]
    ops = [e for e in events if not (e.key.startswith("bignet::") or e.key.startswith("step::") or e.key.startswith("ProfilerStep"))]
    whole = sum(t(e) for e in events if e.key.startswith("step::"))
    whole = whole or sum(t(e) for e in ops)
    print(f"\n{total_label}: {whole / 1e3:.2f} ms of {'CUDA kernel' if device_type == 'cuda' else 'CPU'} time in the profiled steps")
    for e in sorted(ranges, key=t, reverse=True):
        print(f"  {e.key:48s} {t(e) / 1e3:9.2f} ms  {100 * t(e) / whole:5.1f} %")
    print("  top operators:")
    for e in sorted(ops, key=t, reverse=True)[:10]:
        print(f"    {e.key[:60]:60s} {t(e) / 1e3:9.2f} ms  {100 * t(e) / whole:5.1f} %  ({e.count} calls)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch", type=int, default=None, help="training batch (default 80 on CUDA, 2 on the CPU)")
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--gripper", default="chameleon_dhef")
    args = parser.parse_args()

    import torch
    from torch.profiler import ProfilerActivity, profile, record_function

    from biggrasp.network import bignet
    from biggrasp.network.inference import for_inference
    from biggrasp.network.losses import head_loss
    from biggrasp.network.train import cudnn_autotune
    from bench_network import random_training_batch

    device = torch.device(args.device)
    cuda = device.type == "cuda"
    batch = args.batch or (80 if cuda else 2)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    sync = torch.cuda.synchronize if cuda else (lambda: None)

    model = bignet(args.gripper, seed=0).to(device)
    if cuda:
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-4)
    data = random_training_batch(model.head, batch, device)
    autocast = torch.autocast("cuda", dtype=torch.bfloat16) if cuda else contextlib.nullcontext()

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
    print(f"BIG-Net ({args.gripper} head) on {device}{' (' + torch.cuda.get_device_name(device) + ')' if cuda else ''}, torch {torch.__version__}")
    print(f"training: {args.steps} steps of batch {batch} in {wall:.3f} s under the profiler ({batch * args.steps / wall:.1f} images/s)")
    _table(prof, device.type, f"training step x {args.steps}")

    net = for_inference(model.eval(), device=device)
    dtype = torch.bfloat16 if cuda else torch.float32
    net = net.to(dtype)
    x = (0.7 + 0.05 * torch.rand(1, 1, 240, 240, generator=torch.Generator().manual_seed(1))).to(device, dtype).contiguous(memory_format=torch.channels_last)
    handles = _ranges(net, _part_names(net))
    with torch.no_grad():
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
    _table(prof, device.type, f"batch-1 forward ({dtype}, folded) x {args.steps}")


if __name__ == "__main__":
    main()
