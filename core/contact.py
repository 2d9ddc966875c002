"""The interface between rendered views and gripper contact models: what a gripper plugin implements.

A contact model labels every foreground pixel of a view (`ContactModel.label`), evaluates arbitrary grasp
poses on a scene (`ContactModel.evaluate`; the picking simulation calls it at the pose reached) and one
grasp above a table point (`ContactModel.grasp_at`, the ``biggrasp grasp`` command). The plugin manager
checks every gripper's factory output against `ContactModel` and refuses one that does not satisfy it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from biggrasp.grasps import GraspPoses, GraspResults
from biggrasp.maps import MapSpec

if TYPE_CHECKING:
    from biggrasp.config import Config
    from biggrasp.render import RenderedView
    from biggrasp.scene import Scene


@dataclass(frozen=True)
class LabelMaps:
    """Per-pixel grasp labels of one view for one gripper.

    Attributes
    ----------
    mask : (H, W) bool, pixels that were evaluated as grasp centres (the view's foreground).
    maps : name -> array whose last two axes are (H, W), e.g. ``quality`` (H, W) in [0, 1] and
        ``direction`` (3, H, W) unit vectors in the world frame; values outside `mask` are 0.
    units : name -> unit string (``"1"`` for dimensionless, ``"m"``, ``"N"``).
    specs : name -> the `MapSpec` each map was declared with (empty for maps read from a dataset).
    results : the `GraspResults` of the labelled grasps, one per mask pixel in row-major order
        (``np.nonzero(mask)``); quality metrics are applied to them. None for labels read from a dataset.
    metric : name of the quality metric that filled ``quality`` (None if unknown).
    """

    mask: np.ndarray
    maps: Mapping[str, np.ndarray]
    units: Mapping[str, str] = field(default_factory=dict)
    specs: Mapping[str, MapSpec] = field(default_factory=dict)
    results: GraspResults | None = None
    metric: str | None = None

    def select(self, names) -> "LabelMaps":
        """The same labels with only the maps in `names` (unknown names are an error naming them)."""
        missing = [n for n in names if n not in self.maps]
        if missing:
            raise ValueError(f"label maps {missing} not produced; available: {', '.join(self.maps)}")
        return LabelMaps(
            mask=self.mask,
            maps={n: self.maps[n] for n in names},
            units={n: self.units.get(n, "") for n in names},
            specs={n: self.specs[n] for n in names if n in self.specs},
            results=self.results,
            metric=self.metric,
        )

    def replace(self, maps: Mapping[str, np.ndarray], metric: str | None = None) -> "LabelMaps":
        """The same labels with some maps replaced (their specs and units kept)."""
        return LabelMaps(mask=self.mask, maps={**self.maps, **maps}, units=self.units, specs=self.specs, results=self.results,
                         metric=self.metric if metric is None else metric)

    def __post_init__(self) -> None:
        if self.mask.ndim != 2 or self.mask.dtype != bool:
            raise ValueError(f"mask must be (H, W) bool, got {self.mask.shape} {self.mask.dtype}")
        for name, array in self.maps.items():
            if array.shape[-2:] != self.mask.shape:
                raise ValueError(f"map {name!r} has shape {array.shape}, expected (..., {self.mask.shape[0]}, {self.mask.shape[1]})")
        if not self.units and self.specs:
            object.__setattr__(self, "units", {n: s.unit for n, s in self.specs.items()})


@runtime_checkable
class ContactModel(Protocol):
    """What a gripper plugin's ``contact_model`` factory ``(spec, device) -> ContactModel`` returns.

    Attributes
    ----------
    spec : the gripper's validated spec (a `biggrasp.config.Config`).
    device : the Warp device it runs on (``"cpu"``, ``"cuda[:N]"``).
    """

    spec: Config
    device: str

    def label(self, view: RenderedView, scene: Scene) -> LabelMaps:
        """Evaluate every foreground pixel of `view` as a grasp centre on `scene`.

        Returns every map the gripper declares (its `MapSpec` shapes and dtypes, values within their
        bounds inside the mask and 0 outside), ``quality`` filled by the gripper's default metric, and
        the `GraspResults` of the grasps, so that any other quality metric can be applied.
        """
        ...

    def evaluate(self, scene: Scene, poses: GraspPoses) -> GraspResults:
        """The physical outcome of grasps at arbitrary world poses on `scene`.

        Evaluating a label's own poses (``labels.results.poses``) reproduces its results exactly.
        """
        ...

    def grasp_at(self, view: RenderedView, scene: Scene, xy: np.ndarray, approach: np.ndarray | None = None) -> GraspResults:
        """One grasp (G = 1) centred on the surface point above world (x, y): posed by the gripper's own
        rule, or along the unit `approach` axis (3,) when given."""
        ...


CONTACT_MODEL_METHODS = ("label", "evaluate", "grasp_at")


def contact_model_problems(model: object) -> list[str]:
    """What `model` lacks of the `ContactModel` protocol ([] when it satisfies it)."""
    problems = [f"no method {name}()" for name in CONTACT_MODEL_METHODS if not callable(getattr(model, name, None))]
    problems += [f"no attribute {name!r}" for name in ("spec", "device") if not hasattr(model, name)]
    return problems
