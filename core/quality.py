"""Quality metrics: a gripper's physical outcome (forces, seal, wrench, the target's mass and mass centre)
turned into a quality in [0, 1] per grasp.

Metrics are an extension point (`biggrasp.hookspecs.biggrasp_quality_metrics`); these ship with biggrasp:

- ``force_ratio`` — BIG-Net eq. (17): q = exp(-(1 - F / max F)), F the holding force along the approach.
- ``mass_centre`` — eq. (20): q · (1 - |p - c_O| / max_{p' in O} |p' - c_O|), image positions of the grasp
  p, the target's mass centre c_O and the target's pixels O.
- ``lift`` — eq. (20) where the grasp holds its target (``holds``), 0 elsewhere.
- ``wrench_resistance`` — Dex-Net 3.0: the contact's wrench polytope against the target's weight about its
  mass centre plus a disturbance set (`biggrasp.wrench`): max(0, 1 - 1 / margin) where the holding
  mechanism engages, 0 elsewhere: 0 for a grasp at or past its limit, 1/2 for one that holds twice its
  worst load. Needs a gripper that reports `GraspResults.wrench`.

``holds`` (`grasp_holds`) is the same rule for every gripper: the grasp is on an object, and the grasp
holds `safety` times its load: with wrench limits, margin against the weight alone >= safety (and the
mechanism engaged); without them, F >= safety · m g (the holding force against the weight).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.grasps import GraspResults
from biggrasp.wrench import STANDARD_GRAVITY_M_S2, DisturbanceConfig, load_wrenches, wrench_margins

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

__all__ = [
    "STANDARD_GRAVITY_M_S2",
    "QualityContext",
    "QualityMetricFn",
    "force_ratio",
    "grasp_holds",
    "holds",
    "lift_quality",
    "mass_centre_quality",
    "mass_centre_weight_at",
    "mass_centre_weights",
    "target_weights_n",
    "wrench_resistance",
]


@dataclass(frozen=True)
class QualityContext:
    """What a metric knows besides the results: the scene's objects and where each grasp lies in the view.

    Attributes
    ----------
    masses_kg : object id -> mass, kg.
    centres_m : object id -> (3,) world mass centre, metres.
    centres_px : object id -> (2,) image position (u, v) of the mass centre.
    object_ids : (H, W) int, the object each pixel of the view sees (eq. 20's O).
    uv : (G, 2) float64, the image position each grasp's quality refers to: the pixel (u, v) for labels,
        the projected grasp point for a single grasp.
    """

    masses_kg: Mapping[int, float]
    centres_m: Mapping[int, np.ndarray]
    centres_px: Mapping[int, np.ndarray]
    object_ids: np.ndarray
    uv: np.ndarray

    @classmethod
    def of(cls, view, scene, uv: np.ndarray) -> "QualityContext":
        centres = scene.centres_of_mass()
        return cls(
            masses_kg={o.id: o.mass_kg for o in scene.document.objects},
            centres_m=centres,
            centres_px={oid: view.camera.project(np.asarray(com)[None])[0] for oid, com in centres.items()},
            object_ids=np.asarray(view.object_ids),
            uv=np.asarray(uv, dtype=np.float64).reshape(-1, 2),
        )

    @classmethod
    def for_labels(cls, view, scene, mask: np.ndarray) -> "QualityContext":
        """The context of the grasps of a label mask, in ``np.nonzero(mask)`` order."""
        vs, us = np.nonzero(mask)
        return cls.of(view, scene, np.stack([us, vs], axis=-1).astype(np.float64))


QualityMetricFn = Callable[[GraspResults, QualityContext], np.ndarray]


# ---------------------------------------------------------------------------------------------- eq. (20)


def mass_centre_weight_at(uv: np.ndarray, targets: np.ndarray, object_ids: np.ndarray, centres_px: Mapping[int, np.ndarray]) -> np.ndarray:
    """Eq. (20)'s factor 1 - |p - c_O| / max_{p' in O} |p' - c_O| of grasps at image positions `uv`, pixels.

    Parameters
    ----------
    uv : (G, 2) image positions (u, v) of the grasps.
    targets : (G,) int, the object each grasp holds (< 1 for none).
    object_ids : (H, W) int, the object each pixel sees; O is the pixels of the target object.
    centres_px : object id -> (2,) image position (u, v) of its mass centre.

    Returns
    -------
    (G,) float32 in [0, 1]: 0 where the target is no object or has no pixel in the image, and where a
    grasp lies farther from the centre than any pixel of its target; 1 where an object's farthest pixel
    is its centre.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    targets = np.asarray(targets)
    object_ids = np.asarray(object_ids)
    weights = np.zeros(len(uv), dtype=np.float32)
    pv, pu = np.mgrid[0 : object_ids.shape[0], 0 : object_ids.shape[1]]
    for oid in np.unique(targets):
        if oid < 1 or int(oid) not in centres_px:
            continue
        own = object_ids == oid
        if not own.any():
            continue
        cu, cv = centres_px[int(oid)]
        far = np.hypot(pu[own] - cu, pv[own] - cv).max()
        held = targets == oid
        if far < 1e-9:
            weights[held] = 1.0
            continue
        weights[held] = np.clip(1.0 - np.hypot(uv[held, 0] - cu, uv[held, 1] - cv) / far, 0.0, 1.0)
    return weights


def mass_centre_weights(targets: np.ndarray, object_ids: np.ndarray, centres_px: Mapping[int, np.ndarray]) -> np.ndarray:
    """`mass_centre_weight_at` for every pixel of an image: `targets` (H, W) int -> (H, W) float32."""
    targets = np.asarray(targets)
    if targets.shape != np.asarray(object_ids).shape or targets.ndim != 2:
        raise ValueError(f"targets and object_ids must be the same (H, W), got {targets.shape} and {np.asarray(object_ids).shape}")
    v, u = np.mgrid[0 : targets.shape[0], 0 : targets.shape[1]]
    uv = np.stack([u.ravel(), v.ravel()], axis=-1).astype(np.float64)
    return mass_centre_weight_at(uv, targets.ravel(), object_ids, centres_px).reshape(targets.shape)


# ---------------------------------------------------------------------------------------------- lifting


def target_weights_n(targets: np.ndarray, masses_kg: Mapping[int, float]) -> np.ndarray:
    """m g of each grasp's target, newtons (same shape as `targets`; 0 where the target is no object)."""
    targets = np.asarray(targets)
    lookup = np.zeros(max(int(targets.max(initial=0)), max(masses_kg, default=0)) + 1, dtype=np.float64)
    for oid, mass in masses_kg.items():
        lookup[int(oid)] = mass * STANDARD_GRAVITY_M_S2
    out = np.where(targets >= 1, lookup[np.clip(targets, 0, len(lookup) - 1)], 0.0)
    return out.astype(np.float32)


def holds(force_n: np.ndarray, weight_n: np.ndarray, safety: float) -> np.ndarray:
    """Whether a grasp lifts its target: holding force >= safety · m g, and the target is an object."""
    force_n, weight_n = np.asarray(force_n), np.asarray(weight_n)
    return (weight_n > 0) & (force_n >= np.float32(safety) * weight_n)


def grasp_holds(results: GraspResults, context: QualityContext) -> np.ndarray:
    """(G,) bool: whether each grasp holds `results.safety` times its load (module docstring)."""
    weight = target_weights_n(results.target, context.masses_kg)
    if results.wrench is None:
        return holds(results.force_n, weight, results.safety)
    out = np.zeros(len(results), dtype=bool)
    engaged = np.nonzero((weight > 0) & results.contact)[0]  # margins only where the mechanism engages on an object
    if len(engaged):
        limits = results.wrench.take(engaged)
        gravity = load_wrenches(limits.origin, limits.frame, results.target[engaged], context.masses_kg, context.centres_m)
        out[engaged] = wrench_margins(limits, gravity) >= results.safety
    return out


# ---------------------------------------------------------------------------------------------- metrics


@wp.kernel
def _force_ratio_kernel(force: wp.array(dtype=float), max_force: float, out: wp.array(dtype=float)):
    g = wp.tid()
    out[g] = wp.exp(-(1.0 - force[g] / max_force))


def force_ratio(results: GraspResults, context: QualityContext | None = None) -> np.ndarray:
    """Eq. (17): exp(-(1 - F / max F)) per grasp, (G,) float32 in (0, 1] for 0 <= F <= max F.

    Evaluated by a Warp kernel on the CPU in float32 (no fused multiply-add), so it is bit for bit what a
    contact model kernel computing eq. (17) itself finds on the CPU; a CUDA kernel's exp may round one ulp apart.
    """
    wp.init()
    g = len(results)
    out = wp.zeros(g, dtype=float, device="cpu")
    if g:
        wp.launch(_force_ratio_kernel, dim=g, inputs=[wp.array(results.force_n, dtype=float, device="cpu"), float(results.max_force_n)],
                  outputs=[out], device="cpu")
    return np.clip(out.numpy(), np.float32(0.0), np.float32(1.0))


def mass_centre_quality(results: GraspResults, context: QualityContext) -> np.ndarray:
    """Eq. (20): `force_ratio` times the mass-centre factor at each grasp's image position, (G,) float32."""
    weights = mass_centre_weight_at(context.uv, results.target, context.object_ids, context.centres_px)
    return (force_ratio(results) * weights).astype(np.float32)


def lift_quality(results: GraspResults, context: QualityContext) -> np.ndarray:
    """Eq. (20) where the grasp holds its target (`grasp_holds`), 0 elsewhere: (G,) float32."""
    quality = mass_centre_quality(results, context)
    return np.where(grasp_holds(results, context), quality, np.float32(0)).astype(np.float32)


def wrench_resistance(results: GraspResults, context: QualityContext, disturbances: DisturbanceConfig | None = None) -> np.ndarray:
    """Dex-Net 3.0 wrench resistance against the weight plus the disturbance set: max(0, 1 - 1 / margin) where
    the mechanism engages on an object, else 0: (G,) float32 in [0, 1)."""
    if results.wrench is None:
        raise ValueError("wrench_resistance needs grasp results with wrench limits")
    weight = target_weights_n(results.target, context.masses_kg)
    out = np.zeros(len(results), dtype=np.float32)
    engaged = np.nonzero(results.contact & (weight > 0))[0]  # 0 elsewhere: margins only where the mechanism engages
    if len(engaged):
        limits = results.wrench.take(engaged)
        loads = load_wrenches(limits.origin, limits.frame, results.target[engaged], context.masses_kg, context.centres_m,
                              disturbances or DisturbanceConfig())
        margin = wrench_margins(limits, loads)
        with np.errstate(divide="ignore"):
            quality = np.where(margin > 0, 1.0 - 1.0 / np.maximum(margin, 1e-300), 0.0)
        out[engaged] = np.clip(quality, 0.0, 1.0)
    return out
