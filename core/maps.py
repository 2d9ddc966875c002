"""What a gripper's label maps are, declared by the plugin next to the code that makes them.

A `MapSpec` says everything core needs to handle one map without looking at its values: its name,
number of channels, the dtype `label` returns and the dtype on disk, unit, the bounds every value lies
in, how much storing it may change a value, the range and style of its picture, and its channel names.
Records, pictures, ``dataset info`` and the dataset stores work from these declarations alone, for any
number of channels; `check_map` tests a produced array against its declaration.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from biggrasp.config import Config

ArrayDtype = Literal["float32", "int32", "bool"]
StorageDtype = Literal["float16", "float32", "uint8", "bool", "int32"]
Draw = Literal["scalar", "rgb", "binary", "channels", "none"]

RESERVED_NAMES = ("mask",)  # the label mask is stored as its own array
FLOAT16_MAX = 65504.0
MAX_CHANNELS = 64


def float16_error(magnitude: float) -> float:
    """A bound on |float16(x) - x| for |x| <= `magnitude`: half a float16 step at the magnitude.

    Values in [2^k, 2^(k+1)) are 2^(k-10) apart in float16, so rounding changes them by at most 2^(k-11);
    below 2^-14 (subnormals) steps are 2^-24 apart. At a power of two the bound is twice the true worst.
    """
    if magnitude <= 2.0**-14:
        return 2.0**-25
    return 2.0 ** (math.floor(math.log2(magnitude)) - 11)


class MapSpec(Config):
    """One label map of a gripper.

    A map of ``channels`` C is an array of shape (H, W) when C is 1 and (C, H, W) otherwise, of `dtype`,
    with every value inside the label mask within `bounds` and every value outside it 0.
    """

    name: str = Field(min_length=1, max_length=64, pattern=r"^[a-z][a-z0-9_]*$", description="map name: lower case, digits and _")
    channels: int = Field(1, ge=1, le=MAX_CHANNELS, description="C: 1 for an (H, W) map, else (C, H, W)")
    dtype: ArrayDtype = Field("float32", description="dtype of the array `label` returns")
    storage: StorageDtype = Field("float16", description="dtype on disk in a dataset's label store")
    unit: str = Field(description="'1' dimensionless, 'm', 'N', 'rad', ...")
    bounds: tuple[float, float] = Field(description="every value inside the label mask lies in [lo, hi]")
    precision: float = Field(0.0, ge=0.0, le=1.0e4, description="largest |stored - true| on disk in `unit`; 0 for exact storage")
    display: tuple[float, float] | None = Field(None, description="colour range of pictures (default: bounds)")
    draw: Draw = Field("scalar", description="picture: 'scalar' (colour map), 'rgb' (3 channels as colour), 'binary', 'channels' (one panel each), 'none'")
    cmap: str = Field("inferno", description="matplotlib colour map of 'scalar' and 'channels' pictures")
    channel_names: tuple[str, ...] | None = Field(None, description="names of the C channels (records: '<map>_<name>'); default 0..C-1")
    description: str = ""

    @field_validator("name")
    @classmethod
    def _not_reserved(cls, name: str) -> str:
        if name in RESERVED_NAMES:
            raise ValueError(f"a label map may not be called {name!r} (the label mask is stored as its own array)")
        return name

    @model_validator(mode="after")
    def _consistent(self) -> "MapSpec":
        lo, hi = self.bounds
        if not lo <= hi:
            raise ValueError(f"map {self.name!r}: bounds ({lo}, {hi}) must have lo <= hi")
        if self.display is not None and not self.display[0] < self.display[1]:
            raise ValueError(f"map {self.name!r}: display range {self.display} must have lo < hi")
        if self.channel_names is not None and len(self.channel_names) != self.channels:
            raise ValueError(f"map {self.name!r}: {len(self.channel_names)} channel names for {self.channels} channels")
        if self.draw == "rgb" and self.channels != 3:
            raise ValueError(f"map {self.name!r}: draw 'rgb' needs 3 channels, it has {self.channels}")
        if self.draw in ("scalar", "binary") and self.channels != 1:
            raise ValueError(f"map {self.name!r}: draw {self.draw!r} needs 1 channel, it has {self.channels}; use 'channels' or 'rgb'")
        allowed = {"float32": ("float16", "float32", "uint8"), "int32": ("int32",), "bool": ("bool", "uint8")}
        if self.storage not in allowed[self.dtype]:
            raise ValueError(f"map {self.name!r}: {self.dtype} values cannot be stored as {self.storage} (allowed: {', '.join(allowed[self.dtype])})")
        if self.storage != "float16" and self.precision != 0.0:
            raise ValueError(f"map {self.name!r}: {self.storage} storage of {self.dtype} values is exact; precision must be 0")
        magnitude = max(abs(lo), abs(hi))
        if self.storage == "float16":
            if magnitude > FLOAT16_MAX:
                raise ValueError(f"map {self.name!r}: bounds up to {magnitude:g} exceed float16's largest value {FLOAT16_MAX:g}; store it as float32")
            needed = float16_error(magnitude)
            if self.precision < needed:
                raise ValueError(
                    f"map {self.name!r}: float16 storage changes values up to {magnitude:g} {self.unit} by up to {needed:.3g}, "
                    f"more than the declared precision {self.precision:g}; declare precision >= {needed:.3g} or store it as float32"
                )
        if self.storage in ("uint8", "bool"):
            if lo < 0 or hi > (1 if self.storage == "bool" else 255):
                raise ValueError(f"map {self.name!r}: {self.storage} storage holds {'0 and 1' if self.storage == 'bool' else '0..255'}, bounds are ({lo}, {hi})")
        if self.storage == "int32" and (lo < -(2**31) or hi > 2**31 - 1):
            raise ValueError(f"map {self.name!r}: bounds ({lo}, {hi}) exceed int32")
        return self

    @property
    def leading(self) -> tuple[int, ...]:
        """Axes before (H, W): () for one channel, (C,) otherwise."""
        return () if self.channels == 1 else (self.channels,)

    @property
    def display_range(self) -> tuple[float, float]:
        """Colour range of pictures: `display`, else `bounds` (widened where they are one value)."""
        if self.display is not None:
            return self.display
        lo, hi = self.bounds
        return (lo, hi) if hi > lo else (lo - 0.5, hi + 0.5)

    def channel_labels(self) -> tuple[str, ...]:
        """The channel names, or '0'..'C-1'; () for a one-channel map."""
        if self.channels == 1:
            return ()
        return self.channel_names if self.channel_names is not None else tuple(str(k) for k in range(self.channels))

    def shape(self, height: int, width: int) -> tuple[int, ...]:
        return (*self.leading, height, width)


def map_table(specs: Iterable[MapSpec]) -> dict[str, MapSpec]:
    """name -> spec, refusing a name declared twice."""
    table: dict[str, MapSpec] = {}
    for spec in specs:
        if not isinstance(spec, MapSpec):
            raise TypeError(f"expected MapSpec, got {type(spec).__name__}")
        if spec.name in table:
            raise ValueError(f"map {spec.name!r} declared twice")
        table[spec.name] = spec
    return table


def check_map(spec: MapSpec, array: object, mask: np.ndarray) -> str | None:
    """What is wrong with `array` as map `spec` over the (H, W) bool `mask`, or None when it is right.

    Checks the type, shape and dtype, that no value is NaN or infinite, that every value inside the mask
    lies within the bounds (rounded to the array's dtype) and every value outside it is 0.
    """
    if not isinstance(array, np.ndarray):
        return f"is a {type(array).__name__}, expected a NumPy array"
    expected = spec.shape(*mask.shape)
    if array.shape != expected:
        return f"has shape {array.shape}, expected {expected}"
    if array.dtype != np.dtype(spec.dtype):
        return f"has dtype {array.dtype}, expected {spec.dtype}"
    if array.dtype.kind == "f":
        bad = ~np.isfinite(array)
        if bad.any():
            return f"has {int(bad.sum())} NaN or infinite values"
    inside = array[..., mask]
    lo, hi = spec.bounds
    if array.dtype.kind == "f":  # the bounds as the array's precision holds them (0.03 m is 0.030000001 in float32)
        lo, hi = array.dtype.type(lo), array.dtype.type(hi)
    if inside.size:
        low, high = inside.min(), inside.max()
        if low < lo or high > hi:
            count = int(np.count_nonzero((inside < lo) | (inside > hi)))
            return f"has {count} values outside its bounds [{lo:g}, {hi:g}] (min {float(low):.6g}, max {float(high):.6g})"
    outside = array[..., ~mask]
    if outside.size and np.any(outside != 0):
        return f"has {int(np.count_nonzero(outside))} non-zero values outside the label mask"
    return None


def units_of(specs: Mapping[str, MapSpec]) -> dict[str, str]:
    return {name: spec.unit for name, spec in specs.items()}


def float_storage(magnitude: float, precision: float) -> dict[str, object]:
    """``storage`` and ``precision`` for a float map whose values stay within ±`magnitude`: float16 with
    `precision` where float16 rounding stays within it (`float16_error`), else exact float32."""
    if magnitude <= FLOAT16_MAX and float16_error(magnitude) <= precision:
        return {"storage": "float16", "precision": precision}
    return {"storage": "float32", "precision": 0.0}
