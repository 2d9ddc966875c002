"""Batch-1 BIG-Net in a CUDA graph with its head branches on one stream (as captured today) or each on its own
stream after the trunk (`BigNet.forward_raw`'s ``streams``). Nothing is asserted.

    python benchmarks/bench_branch_streams.py [--checkpoint core/models/chameleon_dhef.safetensors] [--size 240]
                                              [--repeats 50]

At batch 1 the three branches' kernels are small (30 x 30 to 240 x 240 px, 32 to 128 channels) and run one
after another; on separate streams they can overlap. The network is the shipped model, BatchNorm folded,
channels-last, in bf16 and fp16, captured with cuDNN autotuning on; each figure is the median (and minimum)
of ``--repeats`` replays, synchronised, the two forms alternating; and whether both give the same maps bit
for bit. It imports only the network code (torch, pydantic, safetensors), so it runs on a GPU machine with
torch alone beside those.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def captured(net, x: torch.Tensor, streams):
    """(replay, outputs): a CUDA graph of ``net(x, streams=streams)`` on the static input `x`."""
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.no_grad(), torch.cuda.stream(side):
        for _ in range(3):
            net(x, streams=streams)
    torch.cuda.current_stream().wait_stream(side)
    torch.cuda.synchronize()
    graph = torch.cuda.CUDAGraph()
    with torch.no_grad(), torch.cuda.graph(graph):
        out = net(x, streams=streams)
    return graph.replay, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=ROOT / "core" / "models" / "chameleon_dhef.safetensors")
    parser.add_argument("--size", type=int, default=240)
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("bench_branch_streams: needs CUDA (branch streams are a GPU feature); nothing timed")
        sys.exit(0)

    from biggrasp.network.checkpoint import load_model
    from biggrasp.network.inference import for_inference

    torch.backends.cudnn.benchmark = True
    model = load_model(args.checkpoint).eval()
    print(f"{args.checkpoint.name} at {args.size} x {args.size}, batch 1, on {torch.cuda.get_device_name()}, torch {torch.__version__}")
    print(f"{'precision':9s} {'one stream ms':>22s} {'branch streams ms':>22s} {'ratio':>6s} {'same maps':>9s}")
    for name, dtype in (("bf16", torch.bfloat16), ("fp16", torch.float16)):
        net = for_inference(model, device="cuda").to(dtype)
        x = (0.7 + 0.05 * torch.rand(1, 1, args.size, args.size, generator=torch.Generator().manual_seed(0))).to("cuda", dtype)
        x = x.contiguous(memory_format=torch.channels_last)
        streams = [torch.cuda.Stream() for _ in net.branches]
        forms = {"one": captured(net, x, None), "split": captured(net, x, streams)}
        times = {k: [] for k in forms}
        for _ in range(args.repeats):
            for key, (replay, _) in forms.items():
                torch.cuda.synchronize()
                t0 = time.perf_counter()
                replay()
                torch.cuda.synchronize()
                times[key].append(1e3 * (time.perf_counter() - t0))
        same = all(torch.equal(forms["one"][1][k], forms["split"][1][k]) for k in forms["one"][1])
        one, split = (statistics.median(times[k]) for k in ("one", "split"))
        print(f"{name:9s} {one:13.3f} ({min(times['one']):.3f}) {split:13.3f} ({min(times['split']):.3f}) {one / split:6.2f} {'yes' if same else 'no':>9s}")


if __name__ == "__main__":
    main()
