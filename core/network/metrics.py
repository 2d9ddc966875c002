"""Prediction errors over foreground pixels (paper eq. 25), accumulated over many batches.

For a unit-vector output (activation ``l2_normalize``) the error is the angle arccos|d̂·d| in degrees; for
every other output it is the mean absolute error |ŷ - y| in the map's unit, metres reported as mm. The
maps the paper names get its symbols: ``direction`` -> ``eps_d_deg``, ``quality`` -> ``eps_q``, ``step`` ->
``eps_s_mm``; any other map ``m`` -> ``eps_m`` (plus ``_deg`` / ``_mm``). Averages are over every mask pixel
of every scene (pixel-weighted, as the paper's).

Beyond eq. 25: a flag output (a sigmoid trained with masked binary cross-entropy, such as the chameleon's
``holds``) is also scored as a classifier at 0.5 (`FlagMeter`: accuracy, precision, recall against the
majority-class rate), and `TopGraspMeter` checks whether the grasps the head's decoding picks from the
predicted maps hold by the labels.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from biggrasp.grasp_picking import ranked_pixels
from biggrasp.heads import GraspDecoding, HeadOutput, NetworkHeadSpec
from biggrasp.network.losses import as_nchw

PAPER_SYMBOLS = {"direction": "eps_d", "quality": "eps_q", "step": "eps_s"}

# Table II of the paper: BIG-Net I (isolated objects) and II (stacked), per scenario.
PAPER_TABLE_II = {
    "BIG-Net II": {
        "s1": {"eps_d_deg": 6.86, "eps_q": 0.085, "eps_s_mm": 0.3},
        "s2": {"eps_d_deg": 6.29, "eps_q": 0.083, "eps_s_mm": 0.4},
        "s3": {"eps_d_deg": 6.87, "eps_q": 0.083, "eps_s_mm": 0.3},
    },
    "BIG-Net I": {
        "s1": {"eps_d_deg": 17.3, "eps_q": 0.192, "eps_s_mm": 0.6},
        "s2": {"eps_d_deg": 12.9, "eps_q": 0.166, "eps_s_mm": 0.4},
        "s3": {"eps_d_deg": 17.4, "eps_q": 0.200, "eps_s_mm": 0.4},
    },
}


def error_kind(output: HeadOutput, unit: str) -> str:
    """'angle' for unit vectors, else 'abs'."""
    return "angle" if output.activation == "l2_normalize" and output.channels > 1 else "abs"


def error_key(output: HeadOutput, unit: str) -> str:
    """The name of an output's error: ``eps_d_deg``, ``eps_q``, ``eps_s_mm``, ``eps_<map>[_deg|_mm]``."""
    base = PAPER_SYMBOLS.get(output.map, f"eps_{output.map}")
    if error_kind(output, unit) == "angle":
        return base + "_deg"
    return base + ("_mm" if unit == "m" else "")


def pixel_errors(output: HeadOutput, unit: str, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(N, H, W) float64 error per pixel, in the reported unit (degrees, mm or the map's unit)."""
    target = as_nchw(target, output.channels).to(torch.float64)
    pred = pred.to(torch.float64)
    if error_kind(output, unit) == "angle":
        cos = (pred * target).sum(dim=1).abs().clamp(0.0, 1.0)
        return torch.rad2deg(torch.arccos(cos))
    err = (pred - target).abs().mean(dim=1)
    return err * 1000.0 if unit == "m" else err


class ErrorMeter:
    """Sums of per-pixel errors and pixel counts over batches; `means` gives eq. 25 per output.

    units : map name -> the map's unit (from its `MapSpec`), which sets degrees / mm.
    """

    def __init__(self, head: NetworkHeadSpec, units: Mapping[str, str], *, positive_map: str | None = None) -> None:
        self.outputs = list(head.outputs)
        self.units = {o.map: units.get(o.map, "1") for o in self.outputs}
        self.keys = {o.map: error_key(o, self.units[o.map]) for o in self.outputs}
        self.sums = {o.map: 0.0 for o in self.outputs}
        self.count = 0
        self.positive_map = positive_map

    def add(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Add one batch; returns {map: (N, H, W) per-pixel error} (0 off the mask) for pictures. With
        `positive_map`, only the foreground pixels where that map's label is above 0 count (e.g. where some
        grasp has quality: the only pixels whose angle or width a planner reads)."""
        mask = batch["mask"].to(torch.bool)
        if self.positive_map is not None:
            label = batch[self.positive_map]
            mask = mask & (label.reshape(mask.shape) > 0).to(mask.device)
        self.count += int(mask.sum())
        per_pixel = {}
        for o in self.outputs:
            err = pixel_errors(o, self.units[o.map], outputs[o.map], batch[o.map].to(outputs[o.map].device))
            err = torch.where(mask.to(err.device), err, torch.zeros_like(err))
            self.sums[o.map] += float(err.sum())
            per_pixel[o.map] = err
        return per_pixel

    def means(self) -> dict[str, float]:
        """{error key: mean over all foreground pixels so far} (NaN before any foreground pixel)."""
        return {self.keys[m]: (s / self.count if self.count else math.nan) for m, s in self.sums.items()}


def flag_outputs(head: NetworkHeadSpec) -> list[HeadOutput]:
    """The head's flag outputs: those trained with ``masked_bce`` (a probability that a 0/1 label is 1)."""
    return [o for o in head.outputs if o.loss == "masked_bce" and o.channels == 1]


class FlagMeter:
    """Confusion counts of each flag output (`flag_outputs`) against its labels over foreground pixels, both
    read as "yes" at >= 0.5 of the output's scale (the decoding's rule for a ``holds_map``).

    `means` gives, per flag map ``m``: ``m_accuracy`` (share of pixels where prediction and label agree),
    ``m_precision`` (share of the pixels predicted yes whose label is yes; None when none is predicted yes),
    ``m_recall`` (share of the labelled-yes pixels predicted yes; None when no label is yes),
    ``m_label_share`` (share of pixels labelled yes) and ``m_majority_accuracy`` (the accuracy of always
    answering the labels' more frequent class, the figure a prediction must beat).
    """

    def __init__(self, head: NetworkHeadSpec) -> None:
        self.outputs = flag_outputs(head)
        self.counts = {o.map: {"tp": 0, "fp": 0, "fn": 0, "tn": 0} for o in self.outputs}

    def add(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> None:
        mask = batch["mask"].to(torch.bool)
        for o in self.outputs:
            pred = outputs[o.map].detach()
            m = mask.to(pred.device)
            yes = (pred[:, 0] >= 0.5 * o.scale)[m]
            truth = (as_nchw(batch[o.map].to(pred.device), 1)[:, 0] >= 0.5 * o.scale)[m]
            c = self.counts[o.map]
            c["tp"] += int((yes & truth).sum())
            c["fp"] += int((yes & ~truth).sum())
            c["fn"] += int((~yes & truth).sum())
            c["tn"] += int((~yes & ~truth).sum())

    def means(self) -> dict[str, float | None]:
        out: dict[str, float | None] = {}
        for name, c in self.counts.items():
            n = sum(c.values())
            positive = c["tp"] + c["fn"]
            share = positive / n if n else None
            out[f"{name}_accuracy"] = (c["tp"] + c["tn"]) / n if n else None
            out[f"{name}_precision"] = c["tp"] / (c["tp"] + c["fp"]) if c["tp"] + c["fp"] else None
            out[f"{name}_recall"] = c["tp"] / positive if positive else None
            out[f"{name}_label_share"] = share
            out[f"{name}_majority_accuracy"] = max(share, 1.0 - share) if share is not None else None
        return out


class TopGraspMeter:
    """Whether the grasps a decoding picks from predicted maps hold, by the labels' ``holds_map``.

    Per scene, the decoding's ranked pixels (`biggrasp.grasp_picking.ranked_pixels`) of the predicted maps
    over the label mask (without the top-layer preference, which needs the pile's geometry); a grasp holds
    when the label of its pixel is >= 0.5. `means` gives ``top1_holds`` (share of the scenes with a grasp whose
    first grasp holds), ``top<k>_holds`` (share of the first `top` grasps of every scene that hold, pooled),
    ``top1_holds_quality_only`` (the same for the first peak of the quality alone, the holds gate left out:
    what the prediction of holds changes), ``scenes`` and ``scenes_with_grasp``. Values are None when no
    scene had a grasp.
    """

    def __init__(self, decoding: GraspDecoding, *, top: int = 5) -> None:
        if decoding.holds_map is None:
            raise ValueError("TopGraspMeter needs a decoding with a holds_map")
        self.decoding = decoding.with_updates(max_grasps=top)
        self.quality_only = decoding.with_updates(max_grasps=1, holds_map=None)
        self.top = int(top)
        self.scenes = self.with_grasp = self.first_held = self.pooled = self.pooled_held = 0
        self.plain_scenes = self.plain_held = 0

    def add(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> None:
        def plane(t: torch.Tensor, i: int) -> torch.Tensor:
            a = t[i].detach().float()
            return a[0] if a.ndim == 3 else a

        names = {self.decoding.quality_map, self.decoding.holds_map} & set(outputs)
        for i in range(batch["mask"].shape[0]):
            maps = {name: plane(outputs[name], i) for name in names}  # decoded on their device
            mask = batch["mask"][i].to(torch.bool)
            held = plane(batch[self.decoding.holds_map], i).cpu().numpy() >= 0.5
            self.scenes += 1
            picked, _ = ranked_pixels(maps, mask, self.decoding)
            if len(picked):
                hold = held[picked[:, 0], picked[:, 1]]
                self.with_grasp += 1
                self.first_held += int(hold[0])
                self.pooled += len(hold)
                self.pooled_held += int(hold.sum())
            plain, _ = ranked_pixels(maps, mask, self.quality_only)
            if len(plain):
                self.plain_scenes += 1
                self.plain_held += int(held[plain[0, 0], plain[0, 1]])

    def means(self) -> dict[str, float | int | None]:
        return {
            "top1_holds": self.first_held / self.with_grasp if self.with_grasp else None,
            f"top{self.top}_holds": self.pooled_held / self.pooled if self.pooled else None,
            "top1_holds_quality_only": self.plain_held / self.plain_scenes if self.plain_scenes else None,
            "scenes": self.scenes,
            "scenes_with_grasp": self.with_grasp,
        }
