"""The layer that dominates BIG-Net's time, alone: each decoder's last ``Up`` (a stride-2
``ConvTranspose2d(64, 128, 9, padding=4, output_padding=1)``, BatchNorm, leaky ReLU; 19.1 GFLOP of the 59.8 per
240 x 240 forward, three times in the network), computed in several equivalent ways. Nothing is asserted.

    python benchmarks/bench_upsample.py [--device cuda] [--batch 80] [--size 120] [--repeats 10]

For each form it prints the training time of the block (forward and backward at ``--batch``, input
``--size`` px, so output twice that) and the batch-1 forward, with the achieved TFLOP/s of the transposed conv's
own multiply-adds (2 x 64 x 128 x 81 / 4 per output pixel, forward; three times that for a training step), and
the largest difference from ``ConvTranspose2d`` in float32 on the same weights (a check that the form is the
same layer). Forms:

* ``convT``        ``nn.ConvTranspose2d`` (what the network uses)
* ``subpixel``     one 5 x 5 conv with 4 x 128 outputs and ``pixel_shuffle`` (`biggrasp.network.subpixel`)
* ``phases``       four dense convs (5 x 5, 5 x 4, 4 x 5, 4 x 4: every tap a real one, none on zeros)
                   interleaved (`phase_conv_transpose` below)

each in channels-last and NCHW memory, bf16 and fp16 autocast on CUDA (float32 on the CPU), the median of
``--repeats`` after warm-up with cuDNN autotuning on; ``fwd ms`` is the training forward alone. On CUDA the
channels-last ``convT`` rows are repeated with ``torch.backends.cudnn.benchmark_limit = 0`` (cuDNN times
every algorithm it has for the shape, not only its heuristics' first ten): ``convT all``.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch
import torch.nn.functional as F
from torch import nn

from biggrasp.network.subpixel import subpixel_conv_transpose

C_IN, C_OUT, K = 64, 128, 9
PAD = (K - 1) // 2


def phase_conv_transpose(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, padding: int) -> torch.Tensor:
    """``conv_transpose2d(x, weight, bias, stride=2, padding, output_padding=1)`` (odd square kernel, padding
    (k - 1) / 2) as one dense conv per output parity (a, b): output pixel 2m + a reads input pixels m + j through
    tap a + padding - 2j, so parity a's kernel holds only those real taps. Channels-last in, channels-last out.
    x: (N, C_in, H, W) -> (N, C_out, 2H, 2W)."""
    k = weight.shape[2]
    spans = [(-((k - 1 - a - padding) // 2), (a + padding) // 2) for a in (0, 1)]  # first, last input offset j
    left, right = -min(s[0] for s in spans), max(s[1] for s in spans)
    padded = F.pad(x, (left, right, left, right))
    w = weight.permute(1, 0, 2, 3)  # (C_out, C_in, k, k): conv2d's layout
    taps = [torch.tensor([a + padding - 2 * j for j in range(j0, j1 + 1)], device=x.device) for a, (j0, j1) in enumerate(spans)]
    n, _, h, wd = x.shape
    channels_last = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    rows = []
    for a, (ja0, ja1) in enumerate(spans):
        cols = []
        for b, (jb0, jb1) in enumerate(spans):
            window = padded[:, :, left + ja0:left + ja1 + h, left + jb0:left + jb1 + wd]
            y = F.conv2d(window, w.index_select(2, taps[a]).index_select(3, taps[b]), bias)  # (N, C_out, H, W)
            cols.append(y.permute(0, 2, 3, 1) if channels_last else y)
        rows.append(torch.stack(cols, dim=3 if channels_last else -1))  # (N, H, W, 2, C) or (N, C, H, W, 2)
    if channels_last:  # (N, H, 2, W, 2, C) -> (N, 2H, 2W, C), seen as NCHW with channels-last strides
        return torch.stack(rows, dim=2).reshape(n, 2 * h, 2 * wd, -1).permute(0, 3, 1, 2)
    return torch.stack(rows, dim=3).reshape(n, -1, 2 * h, 2 * wd)  # (N, C, H, 2, W, 2) -> (N, C, 2H, 2W)


class Block(nn.Module):
    """conv (in one of the forms) -> BatchNorm2d -> leaky ReLU, as the decoders' `Up`."""

    def __init__(self, form: str) -> None:
        super().__init__()
        self.conv = nn.ConvTranspose2d(C_IN, C_OUT, K, stride=2, padding=PAD, output_padding=1)
        self.bn = nn.BatchNorm2d(C_OUT)
        self.form = form

    def transposed(self, x: torch.Tensor) -> torch.Tensor:
        w, b = self.conv.weight, self.conv.bias
        if self.form == "convT":
            return self.conv(x)
        if self.form == "subpixel":
            return subpixel_conv_transpose(x, w, b, PAD)
        return phase_conv_transpose(x, w, b, PAD)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(self.bn(self.transposed(x)), 0.01)


def _median_ms(fn, device, repeats: int) -> float:
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for _ in range(3):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch", type=int, default=None, help="training batch (default 80 on CUDA, 2 on the CPU)")
    parser.add_argument("--size", type=int, default=120, help="input side in px (the output is twice it)")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    batch = args.batch or (80 if cuda else 2)
    out_px = (2 * args.size) ** 2
    flop_fwd = 2 * C_IN * C_OUT * K * K / 4 * out_px  # per image
    print(f"Up(64 -> 128, 9x9, stride 2) on {device}{' (' + torch.cuda.get_device_name(device) + ')' if cuda else ''}, torch {torch.__version__}; "
          f"input {args.size} px, {flop_fwd / 1e9:.2f} GFLOP per image forward")

    gen = torch.Generator().manual_seed(0)
    x32 = torch.randn(2, C_IN, 16, 16, generator=gen, dtype=torch.float64)
    ref = Block("convT").double()
    precisions = [("bf16", torch.bfloat16), ("fp16", torch.float16)] if cuda else [("fp32", None)]
    torch.backends.cudnn.benchmark = True
    print(f"{'form':10s} {'memory':13s} {'prec':5s} {'train ms':>9s} {'img/s':>8s} {'TFLOP/s':>8s} {'fwd ms':>8s} {'b1 fwd ms':>10s} {'TFLOP/s':>8s} {'max |diff|':>11s}")
    runs = [(form, memory) for form in ("convT", "subpixel", "phases") for memory in ("channels-last", "NCHW")]
    if cuda:
        runs.append(("convT all", "channels-last"))
    for form, memory in runs:
        fmt = torch.channels_last if memory == "channels-last" else torch.contiguous_format
        if form == "convT all":
            torch.backends.cudnn.benchmark_limit = 0
        block = Block(form.split()[0]).to(device).to(memory_format=fmt)
        block.load_state_dict(ref.state_dict())
        with torch.no_grad():
            check = Block(form.split()[0]).double()
            check.load_state_dict(ref.state_dict())
            diff = (check.transposed(x32) - ref.transposed(x32)).abs().max().item()
        x = torch.randn(batch, C_IN, args.size, args.size, generator=gen).to(device).contiguous(memory_format=fmt).requires_grad_(True)
        x1 = x[:1].detach().contiguous(memory_format=fmt)
        optimizer = torch.optim.Adam(block.parameters(), lr=1e-4)
        for name, dtype in precisions:
            autocast = torch.autocast(device.type, dtype=dtype) if dtype is not None else contextlib.nullcontext()

            def train() -> None:
                with autocast:
                    y = block(x)
                loss = y.float().square().mean()
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()

            def forward() -> None:
                with autocast:
                    block(x)

            def infer() -> None:
                with torch.no_grad(), autocast:
                    block.transposed(x1)

            block.train()
            t_train = _median_ms(train, device, args.repeats)
            t_fwd = _median_ms(forward, device, args.repeats)
            t_b1 = _median_ms(infer, device, args.repeats)
            print(f"{form:10s} {memory:13s} {name:5s} {t_train:9.2f} {batch / t_train * 1e3:8.0f} {3 * flop_fwd * batch / t_train / 1e9:8.1f} {t_fwd:8.2f} "
                  f"{t_b1:10.3f} {flop_fwd / t_b1 / 1e9:8.1f} {diff:11.2e}")


if __name__ == "__main__":
    main()
