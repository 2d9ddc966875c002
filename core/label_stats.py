"""Per-object statistics of labels: which objects a gripper's labels say it can pick up.

Works for any gripper whose labels carry their `GraspResults`: whether each grasp holds its target is the
one rule of `biggrasp.quality.grasp_holds`, the holding force is `GraspResults.force_n`; objects are those a
view's pixels see.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from biggrasp.contact import LabelMaps
from biggrasp.labelling import label_image
from biggrasp.quality import STANDARD_GRAVITY_M_S2, QualityContext, grasp_holds


def holds_image(labels: LabelMaps, view, scene) -> np.ndarray:
    """(H, W) bool: where the labelled grasp holds its target (`grasp_holds` of the labels' results)."""
    if labels.results is None:
        raise ValueError("labels without grasp results")
    held = grasp_holds(labels.results, QualityContext.for_labels(view, scene, labels.mask))
    return label_image(held, labels.mask, bool)


def object_label_stats(labels: LabelMaps, object_ids: np.ndarray, masses_kg: Mapping[int, float], held: np.ndarray) -> list[dict[str, Any]]:
    """One row per visible object: its labelled pixels, the shares whose mechanism engages (and, for labels
    with a ``sealed`` map, that seal) and that hold it, the best holding force against its weight, whether its
    best-quality pixel holds, and the Pearson correlation of quality with the holding force.

    Parameters
    ----------
    labels : a gripper's labels with their results.
    object_ids : (H, W) int, the object each pixel sees (0 table).
    masses_kg : object id -> mass, kg.
    held : (H, W) bool, `holds_image` of the labels.
    """
    mask = labels.mask
    force = label_image(labels.results.force_n, mask).astype(np.float64)
    contact = label_image(labels.results.contact, mask, bool)
    return _object_rows(labels.maps, mask, object_ids, masses_kg, force, held, contact)


def stored_label_stats(
    maps: Mapping[str, np.ndarray], mask: np.ndarray, object_ids: np.ndarray, masses_kg: Mapping[int, float]
) -> list[dict[str, Any]]:
    """`object_label_stats` from stored maps alone (a dataset keeps no `GraspResults`): the holding force is
    ``force_z`` (N), whether a grasp holds is ``holds`` (0/1); ``quality`` ranks the pixels, ``sealed`` (optional)
    gives the sealed share. Rows carry no contact share.

    Parameters
    ----------
    maps : label maps, each (H, W), with at least ``force_z``, ``holds`` and ``quality``.
    mask : (H, W) bool, labelled pixels.
    object_ids : (H, W) int, the object each pixel sees (0 table).
    masses_kg : object id -> mass, kg.
    """
    missing = {"force_z", "holds", "quality"} - set(maps)
    if missing:
        raise ValueError(f"stored label statistics need the maps {sorted(missing)}")
    force = np.asarray(maps["force_z"], dtype=np.float64)
    held = np.asarray(maps["holds"]) > 0.5
    return _object_rows(maps, mask, object_ids, masses_kg, force, held, None)


def _object_rows(maps, mask, object_ids, masses_kg, force, held, contact) -> list[dict[str, Any]]:
    quality = np.asarray(maps["quality"], dtype=np.float64)
    sealed = np.asarray(maps["sealed"]) > 0.5 if "sealed" in maps else None
    rows = []
    for oid in np.unique(object_ids[mask]):
        if oid < 1:
            continue
        where = mask & (object_ids == oid)
        n = int(where.sum())
        weight = float(masses_kg.get(int(oid), 0.0)) * STANDARD_GRAVITY_M_S2
        f, q = force[where], quality[where]
        best = int(np.argmax(q))
        corr = None
        if n >= 3 and np.std(q) > 0 and np.std(f) > 0:
            corr = float(np.corrcoef(q, f)[0, 1])
        rows.append(
            {
                "object": int(oid),
                "pixels": n,
                "weight_n": weight,
                "contact_share": float(contact[where].mean()) if contact is not None else None,
                "sealed_share": float(sealed[where].mean()) if sealed is not None else None,
                "holding_share": float(held[where].mean()),
                "best_force_n": float(f.max()),
                "best_force_over_weight": float(f.max() / weight) if weight > 0 else None,
                "best_quality_holds": bool(held[where][best]),
                "quality_force_correlation": corr,
            }
        )
    return rows


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Pixel-weighted shares over all objects of `object_label_stats` rows (or of several scenes' rows)."""
    pixels = sum(r["pixels"] for r in rows)
    if not rows or pixels == 0:
        return {"objects": 0, "object_pixels": 0, "contact_share": None, "sealed_share": None, "holding_share": None,
                "best_quality_holds_share": None, "objects_held": 0}

    def share(key: str) -> float | None:
        rated = [r for r in rows if r[key] is not None]
        return sum(r[key] * r["pixels"] for r in rated) / sum(r["pixels"] for r in rated) if rated else None

    return {
        "objects": len(rows),
        "object_pixels": pixels,
        "contact_share": share("contact_share"),
        "sealed_share": share("sealed_share"),
        "holding_share": sum(r["holding_share"] * r["pixels"] for r in rows) / pixels,
        "best_quality_holds_share": sum(r["best_quality_holds"] for r in rows) / len(rows),
        "objects_held": sum(1 for r in rows if r["holding_share"] > 0),
    }
