"""One training step of a gripper's head split over two torchrun processes (gloo, float64), and the checks
that it has the gradients of the same step in one process on the whole batch: the tests of
`biggrasp.network.distributed` for the chameleon (test_train.py) and the jaw's two loss masks
(test_loss_masks.py) share it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.losses import head_loss

# argv: the batch file, the result file, the gripper. Rank 0 saves its gradients, its BatchNorm buffers and
# how many masks each call of `counts` had.
_SCRIPT = """
import sys, torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.distributed import distribute_batchnorm, global_counts
from biggrasp.network.losses import head_loss
torch.set_num_threads(1)
dist.init_process_group("gloo")
rank, world = dist.get_rank(), dist.get_world_size()
batch = {k: v.double() if v.is_floating_point() else v for k, v in torch.load(sys.argv[1]).items()}
rows = list(range(rank, len(batch["depth"]), world))  # this rank's share, as biggrasp train takes it
share = {k: v[rows] for k, v in batch.items()}
model = distribute_batchnorm(bignet(sys.argv[3], config=BigNetConfig(encoder_channels=(16, 8, 8)), seed=0).double()).train()
calls = []
def counts(masks):
    calls.append(len(masks))
    return global_counts(masks)
ddp = DistributedDataParallel(model)  # kept: its hooks average the gradients in backward
outputs, raw = ddp(share["depth"], with_raw=True)
loss, _ = head_loss(model.head, outputs, raw, share, counts=counts)
(loss * world).backward()
if rank == 0:
    grads = {n: p.grad for n, p in model.named_parameters()}
    torch.save({"grads": grads, "buffers": dict(model.named_buffers()), "calls": calls}, sys.argv[2])
dist.destroy_process_group()
"""


def two_process_step(batch: dict[str, torch.Tensor], gripper: str, folder: Path) -> dict:
    """The step on `batch` split over 2 torchrun processes: {"grads", "buffers", "calls"} of rank 0."""
    torch.save(batch, folder / "batch.pt")
    (folder / "step.py").write_text(_SCRIPT)
    torchrun = Path(sys.executable).with_name("torchrun")
    result = subprocess.run([str(torchrun), "--nproc-per-node", "2", str(folder / "step.py"), str(folder / "batch.pt"), str(folder / "two.pt"), gripper],
                            capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    return torch.load(folder / "two.pt")


def one_process_model(batch: dict[str, torch.Tensor], gripper: str):
    """The same network (seed 0, float64) after the same step's backward in one process on all of `batch`."""
    model = bignet(gripper, config=BigNetConfig(encoder_channels=(16, 8, 8)), seed=0).double().train()
    batch = {k: v.double() if v.is_floating_point() else v for k, v in batch.items()}
    outputs, raw = model(batch["depth"], with_raw=True)
    loss, _ = head_loss(model.head, outputs, raw, batch)
    loss.backward()
    return model


def assert_same_gradients(two: dict, model) -> None:
    """Every parameter's gradient of the two-process step within float64 rounding of the one-process one's."""
    largest = max(float(p.grad.abs().max()) for p in model.parameters())
    for name, p in model.named_parameters():
        assert torch.allclose(two["grads"][name], p.grad, rtol=1e-9, atol=1e-12 * largest), (name, float((two["grads"][name] - p.grad).abs().max()), largest)
