"""Comparing grippers on the same clutter: per gripper and object how much of it holds, quality distributions,
the objects only one gripper holds, and a ranking by one quality metric for all of them.

`GripperComparison` collects, scene by scene, each gripper's labels of the same view; `report` turns what it
collected into JSON-ready numbers, and `write_markdown` into the report ``biggrasp compare`` writes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

QUALITY_BINS = 20


@dataclass
class _Tally:
    """One gripper's running totals."""

    scenes: int = 0
    object_pixels: int = 0
    held_pixels: int = 0
    quality_counts: np.ndarray = field(default_factory=lambda: np.zeros(QUALITY_BINS, np.int64))
    ranked_counts: np.ndarray = field(default_factory=lambda: np.zeros(QUALITY_BINS, np.int64))
    quality_sum: float = 0.0
    ranked_sum: float = 0.0
    best_ranked: list[float] = field(default_factory=list)
    seconds: float = 0.0


class GripperComparison:
    """What the same scenes look like to several grippers.

    Parameters
    ----------
    grippers : the gripper names, in the order the report lists them.
    metric : the quality metric every gripper is ranked by (None: each gripper's own ``quality``).
    """

    def __init__(self, grippers: Sequence[str], metric: str | None = None, wrench: Mapping[str, bool] | None = None) -> None:
        self.grippers = list(grippers)
        self.metric = metric
        self.wrench = dict(wrench or {})  # gripper -> whether its holds come from a wrench margin (else force alone)
        self.tallies = {g: _Tally() for g in self.grippers}
        self.objects: list[dict[str, Any]] = []  # one row per (scene, visible object)
        self.failed: dict[str, str] = {}

    def fail(self, gripper: str, reason: str) -> None:
        """`gripper` broke (its plugin raised or returned what it does not declare): left out from now on."""
        self.failed[gripper] = reason

    def add_scene(self, seed: int, document, object_ids: np.ndarray, labels: Mapping[str, Any], held: Mapping[str, np.ndarray],
                  ranked: Mapping[str, np.ndarray], seconds: Mapping[str, float]) -> None:
        """One scene: per gripper its labels, where they hold (H, W) bool, the ranking metric's quality (H, W), and
        the seconds labelling took."""
        names = {o.id: o.name for o in document.objects}
        rows: dict[int, dict[str, Any]] = {}
        for gripper, lab in labels.items():
            tally = self.tallies[gripper]
            tally.scenes += 1
            tally.seconds += seconds.get(gripper, 0.0)
            on_object = lab.mask & (object_ids >= 1)
            quality = np.asarray(lab.maps["quality"], dtype=np.float64)
            rank = np.asarray(ranked[gripper], dtype=np.float64)
            tally.object_pixels += int(on_object.sum())
            tally.held_pixels += int((held[gripper] & on_object).sum())
            tally.quality_counts += np.histogram(quality[on_object], bins=QUALITY_BINS, range=(0.0, 1.0))[0]
            tally.ranked_counts += np.histogram(rank[on_object], bins=QUALITY_BINS, range=(0.0, 1.0))[0]
            tally.quality_sum += float(quality[on_object].sum())
            tally.ranked_sum += float(rank[on_object].sum())
            for oid in np.unique(object_ids[on_object]):
                where = on_object & (object_ids == oid)
                row = rows.setdefault(int(oid), {"seed": seed, "object": int(oid), "name": names.get(int(oid), "?"), "pixels": int(where.sum()),
                                                 "holding_share": {}, "best_quality": {}})
                row["holding_share"][gripper] = float(held[gripper][where].mean())
                row["best_quality"][gripper] = float(rank[where].max())
                tally.best_ranked.append(float(rank[where].max()))
        self.objects.extend(rows[k] for k in sorted(rows))

    def report(self) -> dict[str, Any]:
        """JSON-ready numbers: per gripper the holding share of object pixels, the share of objects it holds
        somewhere, mean quality and the ranking metric's distribution; the per-object rows; the objects one
        gripper alone holds and those none holds; the ranking."""
        active = [g for g in self.grippers if g not in self.failed]
        per_gripper = {}
        for g in active:
            t = self.tallies[g]
            rows = [r for r in self.objects if g in r["holding_share"]]
            per_gripper[g] = {
                "scenes": t.scenes,
                "object_pixels": t.object_pixels,
                "holding_share": t.held_pixels / t.object_pixels if t.object_pixels else None,
                "objects": len(rows),
                "objects_held": sum(1 for r in rows if r["holding_share"][g] > 0),
                "objects_held_share": (sum(1 for r in rows if r["holding_share"][g] > 0) / len(rows)) if rows else None,
                "mean_quality": t.quality_sum / t.object_pixels if t.object_pixels else None,
                "mean_ranked_quality": t.ranked_sum / t.object_pixels if t.object_pixels else None,
                "mean_best_ranked_quality": float(np.mean(t.best_ranked)) if t.best_ranked else None,
                "quality_histogram": t.quality_counts.tolist(),
                "ranked_histogram": t.ranked_counts.tolist(),
                "label_seconds": t.seconds,
            }
        only, none = {g: [] for g in active}, []
        for r in self.objects:
            holders = [g for g in active if r["holding_share"].get(g, 0.0) > 0]
            if len(holders) == 1 and len(active) > 1:
                only[holders[0]].append({k: r[k] for k in ("seed", "object", "name")})
            if not holders:
                none.append({k: r[k] for k in ("seed", "object", "name")})
        ranking = sorted(active, key=lambda g: -(per_gripper[g]["mean_best_ranked_quality"] or 0.0))
        return {
            "grippers": active,
            "failed": dict(self.failed),
            "metric": self.metric,
            "holds_by": {g: "wrench margin" if self.wrench.get(g) else "holding force" for g in active},
            "histogram_range": [0.0, 1.0],
            "per_gripper": per_gripper,
            "objects": self.objects,
            "held_by_one_gripper_only": only,
            "held_by_none": none,
            "ranking": ranking,
        }


def _fmt(value: Any, percent: bool = False) -> str:
    if value is None:
        return "-"
    if percent:
        return f"{100.0 * value:.1f} %"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def write_markdown(report: Mapping[str, Any], path, pictures: Sequence[str], histogram_png: str | None, title: str) -> None:
    """The comparison as markdown beside its pictures (relative names)."""
    grippers = report["grippers"]
    metric = report["metric"] or "each gripper's own quality"
    lines = [f"# {title}", ""]
    lines.append(f"Grippers: {', '.join(grippers)}; ranked by {metric}.")
    if report["failed"]:
        lines += ["", "Left out because their plugin failed:"]
        lines += [f"- `{g}`: {why}" for g, why in report["failed"].items()]
    lines += ["", "## Summary", "",
              "| gripper | scenes | object pixels | pixels that hold | objects held | mean Q | mean ranked Q | mean best ranked Q per object | label s |",
              "|---|---|---|---|---|---|---|---|---|"]
    for g in report["ranking"]:
        s = report["per_gripper"][g]
        lines.append(f"| {g} | {s['scenes']} | {s['object_pixels']} | {_fmt(s['holding_share'], True)} | {s['objects_held']} of {s['objects']} "
                     f"({_fmt(s['objects_held_share'], True)}) | {_fmt(s['mean_quality'])} | {_fmt(s['mean_ranked_quality'])} | "
                     f"{_fmt(s['mean_best_ranked_quality'])} | {s['label_seconds']:.1f} |")
    by_force = [g for g in grippers if report["holds_by"].get(g) == "holding force"]
    lines += ["", "Rows are in ranking order: the mean, over every visible object, of the best ranked quality any of its pixels has.",
              "A pixel holds when its grasp resists the gripper's safety factor times its load (`biggrasp.quality.grasp_holds`): the",
              "weight and its torque about the grasp for grippers that report wrench limits, the weight along the approach alone for"
              + (f" {', '.join(by_force)} (holding force only)." if by_force else " the others (none here).")]
    lines += ["", "## Objects only one gripper holds", ""]
    for g in grippers:
        items = report["held_by_one_gripper_only"].get(g, [])
        lines.append(f"- `{g}` ({len(items)}): " + (", ".join(f"{r['name']} (seed {r['seed']}, id {r['object']})" for r in items) or "none"))
    none = report["held_by_none"]
    lines.append(f"- no gripper ({len(none)}): " + (", ".join(f"{r['name']} (seed {r['seed']}, id {r['object']})" for r in none) or "none"))
    lines += ["", "## Quality distributions", ""]
    if histogram_png:
        lines += [f"![quality distributions]({histogram_png})", ""]
    edges = np.linspace(0.0, 1.0, QUALITY_BINS + 1)
    lines += ["| Q bin | " + " | ".join(grippers) + " |", "|---|" + "---|" * len(grippers)]
    for k in range(QUALITY_BINS):
        lines.append(f"| {edges[k]:.2f}-{edges[k + 1]:.2f} | " + " | ".join(str(report["per_gripper"][g]["ranked_histogram"][k]) for g in grippers) + " |")
    lines += ["", "Counts of object pixels per bin of the ranked quality.", "", "## Per object", "",
              "| seed | id | object | pixels | " + " | ".join(f"{g} holds" for g in grippers) + " | " + " | ".join(f"{g} best Q" for g in grippers) + " |",
              "|---|---|---|---|" + "---|" * (2 * len(grippers))]
    for r in report["objects"]:
        lines.append(f"| {r['seed']} | {r['object']} | {r['name']} | {r['pixels']} | "
                     + " | ".join(_fmt(r["holding_share"].get(g), True) for g in grippers) + " | "
                     + " | ".join(_fmt(r["best_quality"].get(g)) for g in grippers) + " |")
    if pictures:
        lines += ["", "## Side by side", ""]
        lines += [f"![{name}]({name})" for name in pictures]
    path.write_text("\n".join(lines) + "\n")


def save_histogram_png(report: Mapping[str, Any], path) -> None:
    """The ranked-quality distribution of every gripper's object pixels, one line each."""
    from biggrasp.pictures import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    centres = (np.arange(QUALITY_BINS) + 0.5) / QUALITY_BINS
    for g in report["grippers"]:
        counts = np.asarray(report["per_gripper"][g]["ranked_histogram"], dtype=np.float64)
        ax.plot(centres, counts / max(counts.sum(), 1.0), marker="o", label=g)
    ax.set_xlabel(f"quality ({report['metric'] or 'each gripper’s own'})")
    ax.set_ylabel("share of object pixels")
    ax.set_yscale("log")
    ax.legend()
    fig.savefig(path, dpi=90)
    plt.close(fig)
