"""The paper supplement's force experiment: 3D-printed PLA cylinders and tubes grasped on their axis.

Closed cylinders and open tubes (a 1 mm wall) of outer radius 4, 6, 8 and 10 mm stand on the table and
are grasped top-down on their axis with gripping steps of 15 and 25 mm, at the gripper's default spec
(p_in = 0.1 bar, effective p_air = 0.445 bar, μ = 0.99). The supplement's own simulation gives
μ p_in 2π r s + p_air π r² for the closed cylinders and μ p_in 2π r s for the tubes (Tables 2-3,
simulated column, quoted below); the model should reproduce them. A tube needs no special setting: its
bore lies under the pad's head, so the face rests on the rim, cannot seal and only wraps the wall.

    python examples/pla_cylinders.py [--out DIR]

Prints, per case, the model's forces beside the supplement's simulated value and their ratio.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import trimesh

RADII_MM = (4, 6, 8, 10)
STEPS_MM = (15, 25)
WALL_MM = 1.0  # tube wall: printed tubes of about a millimetre (the supplement does not give it)
HEIGHT_M = 0.04  # taller than the deepest step, so the step limit ends the wrap

# Supplement Tables 2-3, simulated column: (outer radius mm, gripping step mm) -> F_z, N.
SUPPLEMENT_TUBES_N = {(4, 15): 3.73, (4, 25): 6.22, (6, 15): 5.60, (6, 25): 9.34, (8, 15): 7.47, (8, 25): 12.45, (10, 15): 9.34, (10, 25): 15.56}
SUPPLEMENT_CLOSED_N = {(4, 15): 5.97, (4, 25): 8.46, (6, 15): 10.64, (6, 25): 14.37, (8, 15): 16.42, (8, 25): 21.40, (10, 15): 23.33, (10, 25): 29.55}


def write_meshes(folder: Path) -> dict[tuple[str, int], Path]:
    """STL files of the closed cylinders and the tubes, keyed by (kind, radius in mm)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for r_mm in RADII_MM:
        r = r_mm / 1000.0
        closed = trimesh.creation.cylinder(radius=r, height=HEIGHT_M, sections=256)
        tube = trimesh.creation.annulus(r_min=r - WALL_MM / 1000.0, r_max=r, height=HEIGHT_M, sections=256)
        for kind, mesh in (("closed", closed), ("tube", tube)):
            paths[(kind, r_mm)] = folder / f"{kind}_r{r_mm}mm.stl"
            mesh.export(paths[(kind, r_mm)])
    return paths


def supplement_forces(folder: Path) -> list[dict]:
    """Each case's model forces (default spec, vertical approach on the axis) and the supplement's value."""
    from biggrasp.plugin_manager import load_registry
    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.view import render_view
    from biggrasp.scene.single import single_object_scene

    registry = load_registry()
    gripper = registry.gripper("chameleon_dhef")
    rows = []
    for (kind, r_mm), path in write_meshes(folder).items():
        scene = single_object_scene(path)
        for s_mm in STEPS_MM:
            spec = gripper.spec_model.parse({"step_limit_m": s_mm / 1000.0})
            model = gripper.contact_model(spec, "cpu")
            view = render_view(scene.geometry(model.bank), overhead_camera(CameraConfig(), scene.table_size_m))
            got = model.grasp_at(view, scene, np.zeros(2), approach=np.array([0.0, 0.0, 1.0])).row(0)
            expected = (SUPPLEMENT_CLOSED_N if kind == "closed" else SUPPLEMENT_TUBES_N)[(r_mm, s_mm)]
            rows.append({"object": kind, "radius_mm": r_mm, "step_mm": s_mm, "supplement_n": expected, **got, "ratio": got["force_z_n"] / expected})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=None, help="folder for the meshes (default: a temporary one)")
    args = parser.parse_args()
    folder = args.out or Path(tempfile.mkdtemp(prefix="pla_cylinders_"))
    print(f"{'object':7s} {'r mm':>4s} {'s mm':>4s} {'F_vac N':>8s} {'F_wrap N':>9s} {'F_infl N':>9s} {'F_z N':>7s} {'supplement N':>12s} {'ratio':>7s} {'sealed':>6s}")
    for row in supplement_forces(folder):
        print(
            f"{row['object']:7s} {row['radius_mm']:4d} {row['step_mm']:4d} {row['force_vac_n']:8.3f} {row['force_wrap_n']:9.3f} {row['force_infl_n']:9.3f} "
            f"{row['force_z_n']:7.3f} {row['supplement_n']:12.2f} {row['ratio']:7.4f} {str(row['sealed']):>6s}"
        )


if __name__ == "__main__":
    main()
