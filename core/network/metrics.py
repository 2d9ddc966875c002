"""Prediction errors over foreground pixels (paper eq. 25), accumulated over many batches.

For a unit-vector output (activation ``l2_normalize``) the error is the angle arccos|d̂·d| in degrees; for
every other output it is the mean absolute error |ŷ - y| in the map's unit, metres reported as mm. The
maps the paper names get its symbols: ``direction`` -> ``eps_d_deg``, ``quality`` -> ``eps_q``, ``step`` ->
``eps_s_mm``; any other map ``m`` -> ``eps_m`` (plus ``_deg`` / ``_mm``). Averages are over every mask pixel
of every scene (pixel-weighted, as the paper's).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from biggrasp.heads import HeadOutput, NetworkHeadSpec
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

    def __init__(self, head: NetworkHeadSpec, units: Mapping[str, str]) -> None:
        self.outputs = list(head.outputs)
        self.units = {o.map: units.get(o.map, "1") for o in self.outputs}
        self.keys = {o.map: error_key(o, self.units[o.map]) for o in self.outputs}
        self.sums = {o.map: 0.0 for o in self.outputs}
        self.count = 0

    def add(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Add one batch; returns {map: (N, H, W) per-pixel error} (0 off the mask) for pictures."""
        mask = batch["mask"].to(torch.bool)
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
