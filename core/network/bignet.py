"""BIG-Net: the shared encoder and trunk, one branch per head branch, built from a gripper's declared head.

The layout is the authors' released code (paper §IV-B, Fig. 7)::

    depth (N, 1, H, W)
      encoder   ConvBNReLU 1->128 k9 s2, 128->64 k3 s2, 64->32 k3 s2          H/8 x W/8
      trunk     3 x ResidualBlock(32)                                         shared by every branch
      branch    3 x ResidualBlock(32) (with CBAM where the head asks)         one per HeadBranch
                Up 32->32 k3, 32->64 k3, 64->128 k9                           back to H x W
                one 3x3 conv 128->C per output, then its activation x scale
      -> {map name: (N, C, H, W)}

The head (branches, outputs, activations, scales, losses) is data declared by the gripper plugin
(`biggrasp.heads.NetworkHeadSpec`), so nothing here names a gripper. With the chameleon's head (CBAM in the
quality and step branches, as in the authors' code; the paper's text names the direction branch) the
network has the authors' 2,409,161 parameters for Q, D and S, plus 1,153 for the head conv of the ``holds``
output the chameleon's head adds (2,410,314).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

import torch
import torch.nn.functional as F
from pydantic import Field, field_validator, model_validator
from torch import nn

from biggrasp.config import Config
from biggrasp.errors import NetworkError
from biggrasp.heads import HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.network.blocks import NEGATIVE_SLOPE, ConvBNReLU, ResidualBlock, Up


class BigNetConfig(Config):
    """The backbone's numbers; the defaults are the paper's (Fig. 7) and the authors' code."""

    in_channels: int = Field(1, ge=1, le=16, description="input channels: one depth image")
    encoder_channels: tuple[int, ...] = Field((128, 64, 32), min_length=1, max_length=6, description="paper: 128, 64, 32")
    encoder_kernels: tuple[int, ...] = Field((9, 3, 3), min_length=1, max_length=6, description="paper: 9x9 first, then 3x3")
    trunk_blocks: int = Field(3, ge=0, le=32, description="shared residual blocks (paper: 3)")
    cbam_reduction: int = Field(16, ge=1, le=1024, description="CBAM channel-MLP reduction (authors: 16)")
    cbam_spatial_kernel: int = Field(3, ge=1, le=15, description="CBAM spatial-gate kernel (authors: 3; the CBAM paper: 7)")
    head_kernel: int = Field(3, ge=1, le=15, description="the conv of each output (authors: 3x3)")
    negative_slope: float = Field(NEGATIVE_SLOPE, ge=0.0, le=1.0, description="leaky ReLU slope (authors: torch's default 0.01)")
    depth_input: Literal["minus_mean", "metres"] = Field(
        "minus_mean",
        description="minus_mean: each image's depth minus its mean over pixels with a return, 0 where none (GG-CNN's "
                    "normalisation; the network then does not depend on the camera's height); metres: the depth as it is",
    )

    @field_validator("encoder_channels")
    @classmethod
    def _channels(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if any(not 1 <= c <= 4096 for c in value):
            raise ValueError(f"channels must be in [1, 4096], got {value}")
        return value

    @field_validator("encoder_kernels", "cbam_spatial_kernel", "head_kernel")
    @classmethod
    def _odd(cls, value: Any) -> Any:
        kernels = value if isinstance(value, tuple) else (value,)
        if any(k < 1 or k > 15 or k % 2 == 0 for k in kernels):
            raise ValueError(f"kernels must be odd and in [1, 15], got {value}")
        return value

    @model_validator(mode="after")
    def _lengths(self) -> "BigNetConfig":
        if len(self.encoder_channels) != len(self.encoder_kernels):
            raise ValueError(f"{len(self.encoder_channels)} encoder channels for {len(self.encoder_kernels)} kernels")
        return self

    @property
    def stride(self) -> int:
        """How much the encoder shrinks the image: H and W must be multiples of it (8 for the paper's)."""
        return 2 ** len(self.encoder_channels)

    @property
    def trunk_channels(self) -> int:
        return self.encoder_channels[-1]


def _activate(output: HeadOutput, x: torch.Tensor) -> torch.Tensor:
    """The output's activation, times its scale. x : (N, C, H, W) raw head output."""
    if output.activation == "sigmoid":
        y = torch.sigmoid(x)
    elif output.activation == "tanh":
        y = torch.tanh(x)
    elif output.activation == "l2_normalize":
        y = F.normalize(x, p=2.0, dim=1, eps=1e-6)
    elif output.activation == "softplus":
        y = F.softplus(x)
    elif output.activation == "identity":
        y = x
    else:  # pragma: no cover - the Literal of HeadOutput.activation lists exactly these
        raise NetworkError(f"unknown activation {output.activation!r} of output {output.map!r}")
    return y * output.scale if output.scale != 1.0 else y


class Branch(nn.Module):
    """One head branch: residual blocks on the trunk's features, a decoder back to full resolution and one
    conv per output. (N, 32, H/8, W/8) -> {map: (N, C, H, W)} before activation."""

    def __init__(self, branch: HeadBranch, config: BigNetConfig) -> None:
        super().__init__()
        c, k, slope = config.encoder_channels, config.encoder_kernels, config.negative_slope
        self.blocks = nn.Sequential(*(
            ResidualBlock(config.trunk_channels, attention=branch.attention, reduction=config.cbam_reduction,
                          spatial_kernel=config.cbam_spatial_kernel, negative_slope=slope)
            for _ in range(branch.blocks)
        ))
        # the encoder mirrored: 32->32 k3, 32->64 k3, 64->128 k9 for the paper's numbers
        ins = (c[-1], *c[::-1][:-1])
        outs = c[::-1]
        self.decoder = nn.Sequential(*(Up(i, o, kk, negative_slope=slope) for i, o, kk in zip(ins, outs, k[::-1])))
        self.heads = nn.ModuleDict({
            o.map: nn.Conv2d(c[0], o.channels, config.head_kernel, padding=(config.head_kernel - 1) // 2) for o in branch.outputs
        })

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        y = self.decoder(self.blocks(x))
        return {name: head(y) for name, head in self.heads.items()}


class BigNet(nn.Module):
    """The BIG-Net encoder-decoder with one gripper's head.

    Parameters
    ----------
    head : the gripper's `NetworkHeadSpec` (branches, outputs, activations, losses).
    config : the backbone's numbers (`BigNetConfig`; the paper's by default).
    gripper, spec : the gripper's name and resolved spec (JSON data), kept for checkpoints; optional.

    ``forward(depth)`` takes ``depth`` (N, in_channels, H, W) float, metres along the optical axis (0 where
    the camera saw nothing; see `BigNetConfig.depth_input` for what the encoder is given), H and W multiples of ``config.stride`` (8), and returns ``{map: (N, C, H, W)}``
    for every output of the head, in the head's order, after its activation and scale (a sigmoid in [0, 1],
    unit vectors per pixel, a step in metres ...). `forward_raw` returns the values before activation.
    """

    def __init__(self, head: NetworkHeadSpec, config: BigNetConfig | None = None, *, gripper: str | None = None,
                 spec: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        if not isinstance(head, NetworkHeadSpec):
            raise NetworkError(f"head must be a NetworkHeadSpec, got {type(head).__name__}")
        names = [b.name for b in head.branches]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise NetworkError(f"the head declares branch {', '.join(map(repr, twice))} twice")
        maps = [o.map for o in head.outputs]
        twice = sorted({n for n in maps if maps.count(n) > 1})
        if twice:
            raise NetworkError(f"the head predicts map {', '.join(map(repr, twice))} twice")
        self.config = config if config is not None else BigNetConfig()
        self.head = head
        self.gripper = gripper
        self.spec = dict(spec) if spec is not None else None
        cfg = self.config
        ins = (cfg.in_channels, *cfg.encoder_channels[:-1])
        self.encoder = nn.Sequential(*(
            ConvBNReLU(i, o, k, stride=2, negative_slope=cfg.negative_slope)
            for i, o, k in zip(ins, cfg.encoder_channels, cfg.encoder_kernels)
        ))
        self.trunk = nn.Sequential(*(
            ResidualBlock(cfg.trunk_channels, negative_slope=cfg.negative_slope) for _ in range(cfg.trunk_blocks)
        ))
        self.branches = nn.ModuleDict({b.name: Branch(b, cfg) for b in head.branches})
        self._outputs = {o.map: o for o in head.outputs}
        for m in self.modules():  # the authors' initialisation
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.xavier_uniform_(m.weight, gain=1.0)

    @property
    def outputs(self) -> dict[str, HeadOutput]:
        """map name -> its `HeadOutput`, in the head's order."""
        return dict(self._outputs)

    def check_input(self, depth: torch.Tensor) -> None:
        """NetworkError unless `depth` is a float (N, in_channels, H, W) tensor with H, W multiples of the stride."""
        if not isinstance(depth, torch.Tensor):
            raise NetworkError(f"depth must be a torch tensor, got {type(depth).__name__}")
        if depth.ndim != 4 or depth.shape[1] != self.config.in_channels:
            raise NetworkError(f"depth must have shape (N, {self.config.in_channels}, H, W), got {tuple(depth.shape)}")
        if not depth.is_floating_point():
            raise NetworkError(f"depth must be a float tensor (metres), got {depth.dtype}")
        s = self.config.stride
        h, w = depth.shape[-2:]
        if h < s or w < s or h % s or w % s:
            raise NetworkError(f"depth images must be multiples of {s} px a side (the encoder halves them {len(self.config.encoder_channels)} times), got {h} x {w}")

    def normalise(self, depth: torch.Tensor) -> torch.Tensor:
        """The encoder's input: with ``depth_input`` minus_mean, depth minus its per-image mean over pixels
        with a return (depth > 0), and 0 where there is none."""
        if self.config.depth_input == "metres":
            return depth
        valid = (depth > 0).to(depth.dtype)
        mean = (depth * valid).sum(dim=(1, 2, 3), keepdim=True) / valid.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1.0)
        return (depth - mean) * valid

    def forward_raw(self, depth: torch.Tensor, *, streams: Sequence[torch.cuda.Stream] | None = None) -> dict[str, torch.Tensor]:
        """{map: (N, C, H, W)} before each output's activation.

        streams : CUDA only, one stream per branch: each branch runs on its own stream once the trunk is done,
            and the caller's stream waits for all of them. The branches are independent, and at batch 1 their
            small kernels leave most of the GPU idle, so they overlap (inside a CUDA graph too: the graph
            records the fork and the join). Same kernels, same results."""
        self.check_input(depth)
        x = self.trunk(self.encoder(self.normalise(depth)))
        raw: dict[str, torch.Tensor] = {}
        if streams is None:
            for branch in self.branches.values():
                raw.update(branch(x))
        else:
            if x.device.type != "cuda" or len(streams) != len(self.branches):
                raise NetworkError(f"streams: one CUDA stream per branch ({len(self.branches)}) for a network on CUDA, "
                                   f"got {len(streams)} for one on {x.device}")
            main = torch.cuda.current_stream(x.device)
            for stream, branch in zip(streams, self.branches.values()):
                stream.wait_stream(main)
                with torch.cuda.stream(stream):
                    x.record_stream(stream)  # the allocator must not reuse the trunk's memory before this stream is done
                    raw.update(branch(x))
            for stream in streams:
                main.wait_stream(stream)
            for value in raw.values():
                value.record_stream(main)
        return {name: raw[name] for name in self._outputs}

    def activate(self, raw: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Each output's activation and scale applied to `forward_raw`'s values."""
        return {name: _activate(self._outputs[name], x) for name, x in raw.items()}

    def forward(self, depth: torch.Tensor, *, with_raw: bool = False, streams: Sequence[torch.cuda.Stream] | None = None):
        """{map: (N, C, H, W)} after activation; with `with_raw`, (that, the values before activation).
        `streams`: see `forward_raw`."""
        raw = self.forward_raw(depth, streams=streams)
        out = self.activate(raw)
        return (out, raw) if with_raw else out


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters (BatchNorm running statistics are buffers, not counted)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def gripper_head(gripper: str, *, spec: Config | Mapping[str, Any] | None = None, registry=None) -> tuple[NetworkHeadSpec, dict[str, Any]]:
    """The head gripper `gripper` declares for `spec` (default: its spec's defaults), and the spec as JSON data.

    NetworkError when the gripper declares no head; the registry's error for an unknown gripper."""
    if registry is None:
        from biggrasp.plugin_manager import load_registry

        registry = load_registry()
    definition = registry.gripper(gripper)
    if definition.network_head is None:
        raise NetworkError(f"gripper {gripper!r} declares no network head, so it cannot be trained or planned with a network")
    if spec is None:
        resolved = definition.spec_model.parse({})
    elif isinstance(spec, Config):
        resolved = spec
    else:
        resolved = definition.spec_model.parse(dict(spec))
    head = definition.network_head(resolved)
    return head, resolved.model_dump(mode="json")


def bignet(
    gripper: str | None = None,
    *,
    weights: str | None = None,
    head: NetworkHeadSpec | None = None,
    spec: Config | Mapping[str, Any] | None = None,
    config: BigNetConfig | None = None,
    seed: int = 0,
    registry=None,
) -> BigNet:
    """Build BIG-Net for a gripper (torchvision style).

    Parameters
    ----------
    gripper : a registered gripper; its plugin's head is attached to the shared backbone.
    weights : a checkpoint (``.safetensors`` with its ``.json`` beside it, or a training run's folder): the
        network it holds, in eval mode. With `gripper` given, the checkpoint must be for that gripper.
    head : a `NetworkHeadSpec` to use instead of a gripper's (no registry needed).
    spec : the gripper's spec (a Config or its JSON data; default its defaults), which sets e.g. output scales.
    config : the backbone's numbers (default: the paper's).
    seed : seeds the initial weights (the global torch RNG is left as it was).
    """
    if weights is not None:
        from biggrasp.network.checkpoint import load_model

        if head is not None or config is not None or spec is not None:
            raise NetworkError("bignet(weights=...) takes the head, spec and network config from the checkpoint; pass only gripper")
        model = load_model(weights)
        if gripper is not None and model.gripper != gripper:
            raise NetworkError(f"{weights}: the checkpoint is for gripper {model.gripper!r}, not {gripper!r}")
        return model
    if head is None:
        if gripper is None:
            raise NetworkError("bignet needs a gripper (or a head)")
        head, spec_data = gripper_head(gripper, spec=spec, registry=registry)
    else:
        spec_data = spec.model_dump(mode="json") if isinstance(spec, Config) else (dict(spec) if spec is not None else None)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return BigNet(head, config, gripper=gripper, spec=spec_data)
