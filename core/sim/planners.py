"""Grasp planners: random, centroid and oracle, on any gripper, labelling only the pixels they need.

A planner looks at the rendered view of the pile as it is now, picks the pixels it wants evaluated, has
the gripper's contact model label just those (`label_pixels`: the model's own `label` on the view with its
mask cut down to them), and turns the one it prefers into a `Grasp` through the gripper's executor
(`Executor.grasp`: where the TCP goes for that label). Labelling is most of a pick's time, so:

- ``random`` (a baseline): one foreground pixel drawn uniformly (seeded); one pixel labelled.
- ``centroid``: the visible object whose mass centre is highest; among its pixels within `radius_px` of
  its mass centre's image, the one of highest quality (the object's pixel nearest that image when none is
  that close); those pixels labelled (a few hundred).
- ``oracle``: the simulator's own labels of every foreground pixel; the best-quality pixel among those whose
  grasp holds its object (``holds``), else the best-quality pixel; no grasp when every quality is 0. Where
  the gripper's head decoding prefers top-layer objects (the chameleon's), a pixel of an object nothing
  rests on (`biggrasp.layers`, from the simulated poses) comes before any other that holds as well. Among
  pixels alike in these, one at least `margin_px` (2) pixels inside its object's holding pixels comes first
  (`interior`), so that the grasp does not sit where its verdict changes.
- ``bignet:CKPT``: a trained BIG-Net checkpoint (`biggrasp train`) of the same gripper: its maps of the
  view's depth, decoded as the gripper's head declares (the best peak of the smoothed quality, posed along
  the predicted direction and, for a jaw, the predicted angle; top-layer objects first where the decoding
  says so, and never a pixel whose predicted ``holds`` is below 0.5 where the head predicts it). Where the
  head predicts a direction map and no yaw, the approach is by default the depth image's surface normal at
  that pixel instead (`ApproachConfig`, `biggrasp.render.depth_normals`: smoothed over the labels' radius,
  from the depth alone); ``approach="network"`` keeps the predicted direction. The contact model evaluates
  that pose for the executor (as it does wherever the arm ends up), and a predicted gripping step (a
  ``step`` map) sets how deep the gripper goes. One pixel's pose evaluated.

Every planner takes an ``exclude`` mask, the pixels it must not choose (`biggrasp.sim.rounds.PileMemory.exclusion`:
around grasps that failed, or that the arm's motion planner turned down, on the pile as it still is); without one
(None) each chooses exactly as above.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.errors import ConfigError
from biggrasp.executor import Executor, Grasp
from biggrasp.render.view import RenderedView
from biggrasp.scene.scene import Scene

PLANNERS = ("random", "centroid", "oracle", "bignet")


@dataclass(frozen=True)
class Choice:
    """A planner's answer: the grasp (None: nothing to grasp) and how many pixels it had labelled."""

    grasp: Grasp | None
    labelled: int


class Planner(Protocol):
    """What the clutter-removal loop asks of a planner."""

    name: str

    def choose(self, view: RenderedView, scene: Scene, model, executor: Executor, rng: np.random.Generator,
               exclude: np.ndarray | None = None) -> Choice:
        """The grasp to attempt on `scene` as `view` shows it, from `model`'s labels of some pixels, at none of
        the pixels where `exclude` ((H, W) bool, or None) is True."""
        ...


def allowed(view: RenderedView, exclude: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: the view's foreground less the `exclude`d pixels."""
    if exclude is None:
        return view.mask
    if exclude.shape != view.mask.shape:
        raise ValueError(f"exclude must be {view.mask.shape}, got {exclude.shape}")
    return view.mask & ~exclude


def label_pixels(model, view: RenderedView, scene: Scene, pixels: np.ndarray) -> LabelMaps:
    """`model`'s labels of the foreground pixels in `pixels` (H, W) bool only (the rest of the view unlabelled)."""
    if pixels.shape != view.mask.shape:
        raise ValueError(f"pixels must be {view.mask.shape}, got {pixels.shape}")
    return model.label(dataclasses.replace(view, mask=pixels & view.mask), scene)


def grasp_of(labels: LabelMaps, view: RenderedView, executor: Executor, v: int, u: int) -> Grasp:
    """The executor's grasp for the labelled pixel (v, u), for the object the pixel sees, with its quality."""
    if labels.results is None or not labels.mask[v, u]:
        raise ValueError(f"pixel (v={v}, u={u}) was not labelled")
    index = int(np.count_nonzero(labels.mask.reshape(-1)[: v * labels.mask.shape[1] + u]))  # row-major order of np.nonzero(mask)
    grasp = executor.grasp(labels.results, index)
    return dataclasses.replace(grasp, object_id=int(view.object_ids[v, u]), pixel=(int(u), int(v)), quality=float(labels.maps["quality"][v, u]))


def top_object(view: RenderedView, scene: Scene, min_pixels: int = 20, mask: np.ndarray | None = None) -> int:
    """The visible object (at least `min_pixels` in view, or in `mask` where given) whose mass centre is
    highest; 0 when none."""
    ids, counts = np.unique(view.object_ids[view.mask if mask is None else mask], return_counts=True)
    visible = {int(i) for i, c in zip(ids, counts) if c >= min_pixels}
    centres = {oid: c for oid, c in scene.centres_of_mass().items() if oid in visible}
    if not centres:
        return 0
    return max(centres, key=lambda oid: (centres[oid][2], -oid))


class RandomPlanner:
    """One foreground pixel drawn uniformly."""

    name = "random"

    def choose(self, view, scene, model, executor, rng, exclude=None) -> Choice:
        v, u = np.nonzero(allowed(view, exclude))
        if len(v) == 0:
            return Choice(None, 0)
        k = int(rng.integers(len(v)))
        pixels = np.zeros_like(view.mask)
        pixels[v[k], u[k]] = True
        labels = label_pixels(model, view, scene, pixels)
        return Choice(grasp_of(labels, view, executor, int(v[k]), int(u[k])), 1)


class CentroidPlanner:
    """The best pixel near the top object's mass centre (see the module docstring)."""

    name = "centroid"

    def __init__(self, radius_px: float = 10.0) -> None:
        self.radius_px = float(radius_px)

    def choose(self, view, scene, model, executor, rng, exclude=None) -> Choice:
        candidates = centroid_candidates(view, scene, self.radius_px, exclude)
        if candidates is None:
            return Choice(None, 0)
        v, u = candidates
        pixels = np.zeros_like(view.mask)
        pixels[v, u] = True
        labels = label_pixels(model, view, scene, pixels)
        k = int(np.argmax(labels.maps["quality"][v, u]))
        return Choice(grasp_of(labels, view, executor, int(v[k]), int(u[k])), len(v))


def centroid_candidates(view: RenderedView, scene: Scene, radius_px: float = 10.0, exclude: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The pixels (v, u) the centroid planner chooses among: the top object's pixels within `radius_px` of
    its mass centre's image, or its one pixel nearest that image when none is that close; None when no
    object is in view. Pixels where `exclude` is True count as not in view."""
    mask = allowed(view, exclude)
    oid = top_object(view, scene, mask=mask)
    if oid == 0:
        return None
    centre = view.camera.project(np.asarray(scene.centres_of_mass()[oid])[None])[0]
    v, u = np.nonzero((view.object_ids == oid) & mask)
    distance = np.hypot(u - centre[0], v - centre[1])
    near = distance <= radius_px
    if not near.any():
        near = np.zeros_like(near)
        near[int(np.argmin(distance))] = True
    return v[near], u[near]


def interior(region: np.ndarray, object_ids: np.ndarray, margin_px: int) -> np.ndarray:
    """(H, W) bool: the pixels of `region` ((H, W) bool) whose every pixel within `margin_px` (the
    (2 margin_px + 1)² square around it) is in `region` and sees the same object (`object_ids`, (H, W));
    `region` itself for a margin of 0. Pixels beyond the image's border count as outside the region."""
    if margin_px < 0:
        raise ValueError(f"margin_px must be >= 0, got {margin_px}")
    from scipy.ndimage import binary_erosion, maximum_filter, minimum_filter

    size = 2 * margin_px + 1
    inside = binary_erosion(region, structure=np.ones((size, size), bool), border_value=0)
    return inside & (minimum_filter(object_ids, size) == maximum_filter(object_ids, size))


class OraclePlanner:
    """The simulator's labels of every foreground pixel: the best pixel that holds, else the best one (none
    when every pixel's quality is 0); with `prefer_top_layer`, among those first the pixels of top-layer
    objects (`biggrasp.layers.top_layer_ids` of the scene). Among pixels alike in both, those `margin_px`
    or more inside their object's holding pixels (`interior`) come first: a grasp on the edge of the region
    its labels hold in changes verdict when the arm arrives a little off."""

    name = "oracle"

    def __init__(self, prefer_top_layer: bool = False, margin_px: int = 2) -> None:
        self.prefer_top_layer = bool(prefer_top_layer)
        if margin_px < 0:
            raise ValueError(f"margin_px must be >= 0, got {margin_px}")
        self.margin_px = int(margin_px)

    def choose(self, view, scene, model, executor, rng, exclude=None) -> Choice:
        if not allowed(view, exclude).any():
            return Choice(None, 0)
        labels = model.label(view, scene)
        v, u = np.nonzero(labels.mask if exclude is None else labels.mask & ~exclude)
        quality = np.asarray(labels.maps["quality"][v, u], dtype=np.float64)
        holds = np.asarray(labels.maps["holds"][v, u]) > 0.5 if "holds" in labels.maps else np.zeros(len(v), bool)
        top = np.zeros(len(v), bool)
        if self.prefer_top_layer:
            from biggrasp.layers import top_layer_ids

            top = np.isin(view.object_ids[v, u], sorted(top_layer_ids(scene)))
        if len(v) == 0:
            return Choice(None, 0)
        holding = np.zeros_like(labels.mask)
        holding[v[holds], u[holds]] = True
        inner = interior(holding, view.object_ids, self.margin_px)[v, u]
        # best first by: holds (where any pixel holds), then on a top-layer object, then inside the holding
        # region, then quality
        k = int(np.lexsort((-quality, ~inner, ~top, ~holds))[0])
        if not quality[k] > 0.0:
            k = int(np.argmax(quality))
            if not quality[k] > 0.0:
                return Choice(None, int(len(v)))  # the simulator sees no grasp it believes in anywhere
        return Choice(grasp_of(labels, view, executor, int(v[k]), int(u[k])), int(len(v)))


class BigNetPlanner:
    """A trained network's best grasp (see the module docstring)."""

    name = "bignet"

    def __init__(self, checkpoint: str, gripper: str | None = None, approach=None) -> None:
        """`approach`: an `ApproachConfig` (None: its defaults), where the grasp's axis comes from."""
        from biggrasp.network.checkpoint import load_model, resolve_checkpoint
        from biggrasp.render.depth_normals import ApproachConfig

        self.approach = ApproachConfig() if approach is None else approach

        self.checkpoint = resolve_checkpoint(checkpoint)
        self.network = load_model(self.checkpoint)
        if gripper is not None and self.network.gripper != gripper:
            raise ConfigError(f"planner 'bignet': {self.checkpoint} was trained for gripper {self.network.gripper!r}, not {gripper!r}")
        self.approach.resolve(self.network.head.decoding)  # 'depth' for a head it does not apply to is refused here

    def choose(self, view, scene, model, executor, rng, exclude=None) -> Choice:
        from biggrasp.grasp_picking import pick_grasps
        from biggrasp.network.plan import STEP_MAP, network_outputs, with_approach

        if not allowed(view, exclude).any():
            return Choice(None, 0)
        maps = network_outputs(self.network, view.depth)
        decoding = self.network.head.decoding
        preferred = None
        if decoding.prefer_top_layer:
            from biggrasp.layers import top_layer_mask

            preferred = top_layer_mask(view, scene)
        # the decoding's best peak among the allowed pixels (its quality smoothed over them, as over the foreground)
        ranked = pick_grasps(maps, allowed(view, exclude), view, decoding.with_updates(max_grasps=1), preferred, extra_maps=(STEP_MAP,))
        if len(ranked.pixels) == 0:
            return Choice(None, 0)
        ranked = with_approach(ranked, view.depth, view.camera, decoding, self.approach)
        u, v = (int(x) for x in ranked.pixels[0])
        grasp = executor.grasp(model.evaluate(scene, ranked.poses.take(np.arange(1))), 0)
        depth = self.gripping_depth(ranked, grasp)
        return Choice(dataclasses.replace(grasp, object_id=int(view.object_ids[v, u]), pixel=(u, v), quality=float(ranked.quality[0]), depth_m=depth), 1)

    def gripping_depth(self, ranked, evaluated: Grasp) -> float:
        """How far past O the gripper goes for the best of `ranked` (`RankedGrasps`): the predicted step
        (at least 0) where the head predicts one, else the contact model's at the pose (`evaluated.depth_m`)."""
        from biggrasp.network.plan import STEP_MAP

        return max(float(ranked.values[STEP_MAP][0]), 0.0) if STEP_MAP in ranked.values else evaluated.depth_m


def _prefers_top_layer(gripper: str | None, registry=None) -> bool:
    """Whether `gripper`'s head decoding (at its spec's defaults) prefers top-layer objects; False without one.
    `registry`: the caller's plugin registry (None: loaded here)."""
    if gripper is None:
        return False
    if registry is None:
        from biggrasp.plugin_manager import load_registry

        registry = load_registry()
    definition = registry.gripper(gripper)
    if definition.network_head is None:
        return False
    return bool(definition.network_head(definition.spec_model.parse({})).decoding.prefer_top_layer)


def make_planner(spec: str, gripper: str | None = None, registry=None, approach: str | None = None) -> Planner:
    """The planner a ``--planner`` value names: random, centroid, oracle, or bignet:CKPT (a checkpoint file
    or training run folder; refused when trained for another gripper than `gripper`). `registry`: the
    caller's plugin registry, for the oracle's reading of the gripper's head decoding (None: loaded here).
    `approach`: the bignet planner's approach source, ``network`` or ``depth`` (`ApproachConfig.source`;
    None: its default); refused for the other planners, which take the labels' pose."""
    name, _, argument = spec.partition(":")
    if approach is not None and name != "bignet":
        raise ConfigError(f"approach {approach!r} is an option of the bignet planner; planner {spec!r} takes the labels' pose")
    if name == "random" and not argument:
        return RandomPlanner()
    if name == "centroid" and not argument:
        return CentroidPlanner()
    if name == "oracle" and not argument:
        return OraclePlanner(prefer_top_layer=_prefers_top_layer(gripper, registry))
    if name == "bignet":
        if not argument:
            from biggrasp.models import require_default_checkpoint

            needs = "planner 'bignet' needs a trained BIG-Net checkpoint (--planner bignet:PATH, a .safetensors file or a 'biggrasp train' run folder)"
            argument = str(require_default_checkpoint(gripper, needs))  # else the shipped model of the gripper
        from biggrasp.render.depth_normals import ApproachConfig

        return BigNetPlanner(argument, gripper, ApproachConfig() if approach is None else ApproachConfig.parse({"source": approach}))
    raise ConfigError(f"unknown planner {spec!r}; choose from random, centroid, oracle, bignet (the gripper's shipped model) or bignet:CKPT")
