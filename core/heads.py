"""Network-head specs: what a gripper's output head on the shared BIG-Net backbone predicts, and how its
maps decode into ranked grasps.

A head is a data description, declared by the gripper next to its maps: branches of outputs (each
output a label map with its channels, activation and loss), and a `GraspDecoding` saying how predicted
maps become ranked grasp poses (`biggrasp.grasp_picking.pick_grasps`). The networks are built from these
descriptions; nothing here imports torch.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from pydantic import Field, model_validator

from biggrasp.config import Config
from biggrasp.maps import MapSpec

Activation = Literal["sigmoid", "tanh", "l2_normalize", "identity", "softplus"]
Loss = Literal["masked_mse", "masked_bce", "masked_cosine"]


class HeadOutput(Config):
    """One predicted map: ``activation(x) * scale`` over its channels, trained with `loss` on the mask.

    `loss_where` names the pixels the loss is taken over: None, every pixel of the label mask (the
    foreground); a map name, only the mask pixels where that map's *label* is above 0. The map must be a
    one-channel output of the same head (`NetworkHeadSpec` checks). An output that is meaningful only where
    a grasp exists (the jaw's angle and width, which are labelled with defaults where no yaw has quality)
    names the quality map, as GG-CNN trains them; its loss is then the mean over those pixels (0 for a
    batch that has none).
    """

    map: str = Field(description="the label map this output predicts")
    channels: int = Field(ge=1, le=64, description="must equal the map's channels")
    activation: Activation = Field(description="sigmoid for [0, 1] maps, tanh for [-1, 1], l2_normalize for unit vectors per pixel")
    scale: float = Field(1.0, gt=0.0, le=1.0e4, description="factor after the activation (a sigmoid step scaled to metres, say)")
    loss: Loss = Field("masked_mse", description="masked over the label mask (BIG-Net eqs. 21-24: masked MSE)")
    loss_weight: float = Field(1.0, ge=0.0, le=1.0e3)
    loss_where: str | None = Field(None, min_length=1, max_length=64,
                                   description="the loss only over mask pixels whose label of this map (a one-channel output of the head) is > 0; "
                                               "None: every mask pixel")


class HeadBranch(Config):
    """A branch of the shared trunk: residual blocks, a decoder and one 3x3 head per output."""

    name: str = Field(min_length=1, max_length=64)
    outputs: list[HeadOutput] = Field(min_length=1, max_length=16)
    attention: bool = Field(False, description="residual blocks with CBAM attention (BIG-Net's quality and step branches, as in the authors' code)")
    blocks: int = Field(3, ge=0, le=32, description="residual blocks of the branch (BIG-Net: 3)")


class GraspDecoding(Config):
    """How maps become ranked grasps (GG-CNN's procedure): smooth the quality map with a Gaussian, take its
    local maxima inside the mask above a threshold, best first; pose each peak pixel from the maps."""

    quality_map: str = Field("quality", description="the map that ranks grasps")
    smoothing_sigma_px: float = Field(2.0, ge=0.0, le=50.0, description="Gaussian filter of the quality map, pixels (GG-CNN: 2)")
    min_distance_px: int = Field(5, ge=1, le=1000, description="peaks at least this far apart (peak_local_max min_distance)")
    threshold: float = Field(0.05, ge=0.0, le=1.0, description="peaks below this smoothed quality are dropped")
    max_grasps: int = Field(20, ge=1, le=10000)
    approach: Literal["vertical", "map"] = Field("vertical", description="approach axis: straight down, or the unit vector in approach_map")
    approach_map: str | None = Field(None, description="(3, H, W) map of unit approach axes, with approach 'map'")
    angle_maps: tuple[str, str] | None = Field(None, description="(cos 2φ, sin 2φ) maps: yaw φ = atan2(sin, cos) / 2 about the approach axis")
    width_map: str | None = Field(None, description="map of the opening width, reported with each grasp")
    holds_map: str | None = Field(None, description="map flagging grasps that hold (1) or not (0): pixels below 0.5 are never proposed, where the maps carry it")
    prefer_top_layer: bool = Field(False, description="rank grasps on objects nothing rests on before the others (biggrasp.layers)")

    @model_validator(mode="after")
    def _approach_map(self) -> "GraspDecoding":
        if (self.approach == "map") != (self.approach_map is not None):
            raise ValueError("approach 'map' needs approach_map, and approach_map needs approach 'map'")
        return self


class NetworkHeadSpec(Config):
    """A gripper's head: its branches and how their maps decode into grasps."""

    branches: list[HeadBranch] = Field(min_length=1, max_length=16)
    decoding: GraspDecoding

    @model_validator(mode="after")
    def _loss_where(self) -> "NetworkHeadSpec":
        channels = {o.map: o.channels for o in self.outputs}
        for o in self.outputs:
            if o.loss_where is None:
                continue
            if o.loss_where not in channels:
                raise ValueError(f"output {o.map!r}: loss_where {o.loss_where!r} is not an output of this head (its outputs: {', '.join(channels)})")
            if channels[o.loss_where] != 1:
                raise ValueError(f"output {o.map!r}: loss_where {o.loss_where!r} has {channels[o.loss_where]} channels; it must be a one-channel map")
        return self

    @property
    def outputs(self) -> list[HeadOutput]:
        return [o for b in self.branches for o in b.outputs]

    def problems(self, maps: Mapping[str, MapSpec]) -> list[str]:
        """What does not fit the gripper's declared maps ([] when all fits)."""
        out = []
        seen: set[str] = set()
        for o in self.outputs:
            if o.map in seen:
                out.append(f"map {o.map!r} is predicted twice")
            seen.add(o.map)
            if o.map not in maps:
                out.append(f"output {o.map!r} is not a declared map")
            elif maps[o.map].channels != o.channels:
                out.append(f"output {o.map!r} has {o.channels} channels, the map {maps[o.map].channels}")
        d = self.decoding
        named = [("quality_map", d.quality_map, 1), ("approach_map", d.approach_map, 3), ("width_map", d.width_map, 1)]
        named += [("angle_maps", name, 1) for name in (d.angle_maps or ())]
        optional = {"holds_map"}  # used where the maps carry it (the labels; a head that predicts it)
        named.append(("holds_map", d.holds_map, 1))
        for field_name, name, channels in named:
            if name is None:
                continue
            if name not in maps:
                out.append(f"decoding.{field_name} {name!r} is not a declared map")
            elif maps[name].channels != channels:
                out.append(f"decoding.{field_name} {name!r} needs {channels} channel(s), the map has {maps[name].channels}")
            elif name not in seen and field_name not in optional:
                out.append(f"decoding.{field_name} {name!r} is not predicted by any output")
        return out
