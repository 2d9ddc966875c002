"""chameleon_dhef: Warp kernel against the NumPy reference, label maps of scenes, CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from biggrasp.plugins.chameleon_dhef.kernel import evaluate_grasps
from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel, scene_heightfield
from biggrasp.plugins.chameleon_dhef.reference import evaluate_grasps_reference
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from pad_scenes import agree, field_of

NEW_MAPS = ("quality_lift", "holds", "weight", "target", "reached", "grasp_point", "approach")


@pytest.fixture(scope="module")
def scene_field(builtin_scenes, builtin_pipeline):
    spec = ChameleonSpec()
    scene = builtin_scenes[0]
    field = scene_heightfield(scene.geometry(builtin_pipeline.bank), scene.table_size_m, spec)
    view = builtin_pipeline.render(scene)
    return spec, scene, view, field


@pytest.mark.parametrize("approach", ["normal", "vertical"])
def test_kernel_matches_reference_on_scene_pixels(scene_field, approach) -> None:
    spec, _, view, field = scene_field
    spec = spec.with_updates(approach=approach)
    model = ChameleonContactModel(spec)
    rng = np.random.default_rng(0)
    pick = rng.choice(int(view.mask.sum()), size=250, replace=False)
    points = view.points_world()[view.mask][pick]
    axes = model.approach(view, points, view.object_ids[view.mask][pick])
    agree(evaluate_grasps(field, points, axes, spec), evaluate_grasps_reference(field, points, axes, spec))


@pytest.mark.parametrize("seed", [1, 2])
def test_kernel_matches_reference_on_random_clutter_and_tilts(seed: int) -> None:
    """Boxes, cylinders, balls and tubes at random poses; grasp points on the surface or off it, tilts up to 50 degrees."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    meshes = []
    for k in range(10):
        kind = k % 4
        if kind == 0:
            m = trimesh.creation.box(rng.uniform(0.01, 0.05, 3))
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=rng.uniform(0.003, 0.02), height=rng.uniform(0.01, 0.06), sections=64)
        elif kind == 2:
            m = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.005, 0.025))
        else:
            m = trimesh.creation.annulus(r_min=0.004, r_max=rng.uniform(0.006, 0.012), height=rng.uniform(0.01, 0.04), sections=64)
        T = np.eye(4)
        if rng.random() < 0.5:
            T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        T[:2, 3] = rng.uniform(-0.05, 0.05, 2)
        T[2, 3] = -(m.vertices @ T[:3, :3].T)[:, 2].min() + rng.uniform(0.0, 0.02)
        meshes.append((m, T))
    field = field_of(meshes, half_m=0.08)
    xy = rng.uniform(-0.06, 0.06, (240, 2))
    h, _ = field.sample(xy)
    points = np.c_[xy, h] + np.r_[np.zeros((160, 3)), rng.normal(0.0, 0.0003, (80, 3))]
    tilt, heading = rng.uniform(0.0, 0.9, 240), rng.uniform(0.0, 2 * np.pi, 240)
    axes = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    axes[:60] = (0.0, 0.0, 1.0)
    spec = ChameleonSpec(step_limit_m=float(rng.uniform(0.005, 0.03)), airtight=bool(seed % 2))
    agree(evaluate_grasps(field, points, axes, spec), evaluate_grasps_reference(field, points, axes, spec))


def test_labels_have_the_documented_shapes_and_ranges(scene_field, registry) -> None:
    spec, scene, view, _ = scene_field
    definition = registry.gripper("chameleon_dhef")
    labels = definition.contact_model(spec, "cpu").label(view, scene)
    m, mask = labels.maps, labels.mask
    assert np.array_equal(mask, view.mask)
    for name in ("direction", "grasp_point", "approach"):
        assert m[name].shape == (3, 240, 240) and m[name].dtype == np.float32
    for name in ("quality", "quality_basic", "quality_lift", "step", "force_z", "holds", "weight", "reached"):
        assert m[name].shape == (240, 240) and m[name].dtype == np.float32, name
    assert np.allclose(np.linalg.norm(m["direction"][:, mask], axis=0), 1.0, atol=1e-5)
    assert np.allclose(np.linalg.norm(m["approach"][:, mask], axis=0), 1.0, atol=1e-5)
    assert (m["approach"][2][mask] >= np.cos(spec.max_tilt_rad) - 1e-6).all()
    assert (m["quality_basic"][mask] > 0).all() and (m["quality_basic"][mask] <= 1).all()
    assert (m["quality"][mask] >= 0).all() and (m["quality"][mask] <= m["quality_basic"][mask] + 1e-7).all()
    assert np.array_equal(m["quality_lift"], np.where(m["holds"] > 0, m["quality"], 0))
    assert (m["step"][mask] >= 0).all() and (m["step"][mask] <= spec.pad_height_m + 1e-6).all()
    for name, array in m.items():
        assert not np.any(array[..., ~mask]), f"{name} is non-zero outside the mask"
    assert np.allclose(m["force_z"], m["force_vac"] + m["force_wrap"] + m["force_infl"], atol=1e-4)
    # holds: F_z reaches 1.5 m g of the target, whose weight is the document's mass times g
    masses = {o.id: o.mass_kg for o in scene.document.objects}
    t = m["target"][mask]
    expected_weight = np.array([masses.get(int(k), 0.0) * 9.80665 for k in t], dtype=np.float32)
    np.testing.assert_allclose(m["weight"][mask], expected_weight, rtol=1e-6)
    np.testing.assert_array_equal(m["holds"][mask] > 0, (expected_weight > 0) & (m["force_z"][mask] >= 1.5 * m["weight"][mask]))
    # each grasp point lies on the pixel's own surface point along its approach, within 0.5 mm for nearly all
    offset = np.linalg.norm(m["grasp_point"][:, mask].T - view.points_world()[mask], axis=1)
    assert np.mean(offset <= 5e-4) > 0.9
    assert set(labels.units) >= set(m)


def test_normal_labels_hold_more_objects_than_vertical_ones(scene_field) -> None:
    spec, scene, view, _ = scene_field
    normal = ChameleonContactModel(spec).label(view, scene)
    vertical = ChameleonContactModel(spec.with_updates(approach="vertical")).label(view, scene)
    mask = view.mask
    assert normal.maps["sealed"][mask].mean() > vertical.maps["sealed"][mask].mean()
    assert normal.maps["holds"][mask].mean() > vertical.maps["holds"][mask].mean()
    assert np.all(vertical.maps["approach"][2][mask] == 1.0)


def test_mass_centre_weighting_peaks_at_the_mass_centre(scene_field) -> None:
    spec, scene, view, _ = scene_field
    labels = ChameleonContactModel(spec).label(view, scene)
    ratio = np.divide(labels.maps["quality"], labels.maps["quality_basic"], out=np.zeros((240, 240), np.float32), where=view.mask)
    target = labels.maps["target"]
    for obj in scene.document.objects:
        where = (view.object_ids == obj.id) & (target == obj.id)
        if where.sum() < 50:
            continue
        u, v = view.camera.project(np.asarray(obj.centre_of_mass_m)[None])[0]
        pv, pu = np.nonzero(where)
        nearest = np.argmin(np.hypot(pu - u, pv - v))
        farthest = np.argmax(np.hypot(pu - u, pv - v))
        assert ratio[pv[nearest], pu[nearest]] > ratio[pv[farthest], pu[farthest]]


def test_same_scene_gives_identical_labels(scene_field) -> None:
    spec, scene, view, _ = scene_field
    model = ChameleonContactModel(spec)
    a, b = model.label(view, scene), model.label(view, scene)
    for name in a.maps:
        assert np.array_equal(a.maps[name], b.maps[name])


def test_split_and_fused_layouts_give_the_same_labels_bit_for_bit(scene_field) -> None:
    """Scene pixels along their normals, straight down and tilted at random, some off the surface; 301 grasps
    so that the split layout's CPU chunks end with a partial one."""
    from biggrasp.plugins.chameleon_dhef import kernel

    spec, _, view, field = scene_field
    rng = np.random.default_rng(3)
    pick = rng.choice(int(view.mask.sum()), size=301, replace=False)
    points = view.points_world()[view.mask][pick] + np.r_[np.zeros((200, 3)), rng.normal(0.0, 0.002, (101, 3))]
    axes = ChameleonContactModel(spec).approach(view, points, view.object_ids[view.mask][pick])
    axes[:80] = (0.0, 0.0, 1.0)
    tilt, heading = rng.uniform(0.0, 0.8, 60), rng.uniform(0.0, 2 * np.pi, 60)
    axes[80:140] = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    assert len(points) % kernel.CPU_CHUNK != 0
    split = evaluate_grasps(field, points, axes, spec, layout="split")
    fused = evaluate_grasps(field, points, axes, spec, layout="fused")
    # both passes and both approaches are exercised
    assert split.reached.any() and not split.reached.all()
    assert (split.force_z_n != 0).any() and split.sealed.any()
    # nor do they depend on the grasps per launch (a chunk of 7 grasps, 5 fused threads striding over them)
    # nor on the order they are computed in (sorted along the field's grid, put back)
    spatial = [evaluate_grasps(field, points, axes, spec, layout=layout, order="spatial") for layout in ("split", "fused")]
    for other in (evaluate_grasps(field, points, axes, spec, layout="split", chunk=7), evaluate_grasps(field, points, axes, spec, layout="fused", chunk=5), split, *spatial):
        for name, value in vars(fused).items():
            np.testing.assert_array_equal(getattr(other, name), value, err_msg=name)


def test_cuda_chunk_fits_a_quarter_of_the_free_memory(scene_field, monkeypatch) -> None:
    """The split layout's scratch per grasp is what `_launch_split` allocates (counted on the CPU), and the CUDA
    chunk shrinks to fit a quarter of the free memory, within its bounds."""
    from biggrasp.plugins.chameleon_dhef import kernel

    spec, _, view, field = scene_field
    points = view.points_world()[view.mask][:40]
    axes = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    allocated = []
    empty = kernel.wp.empty

    def counting_empty(shape, dtype=float, device=None, **kwargs):
        array = empty(shape, dtype=dtype, device=device, **kwargs)
        allocated.append(array.capacity)
        return array

    monkeypatch.setattr(kernel, "_launch_fused", None)  # the split layout only
    monkeypatch.setattr(kernel.wp, "empty", counting_empty)
    kernel.evaluate_grasps(field, points, axes, spec, layout="split", chunk=len(points))
    outputs = (11 * 4 + 2 * 12) * len(points)  # _Outputs: 11 scalars and 2 vec3 a grasp
    ny, nx = field.shape
    quads = (ny - 1) * (nx - 1) * (16 + 1)  # the field's cell quads and steep flags (once, not per grasp)
    per_grasp = (sum(allocated) - outputs - quads) / len(points)
    assert per_grasp == kernel.split_scratch_bytes(spec)
    monkeypatch.undo()

    class Device:
        def __init__(self, free):
            self.free_memory = free

    for free, chunk in ((10**12, kernel.CUDA_CHUNK), (10**9, 10**9 // 4 // kernel.split_scratch_bytes(spec)), (10**6, kernel.CUDA_MIN_CHUNK)):
        monkeypatch.setattr(kernel.wp, "get_device", lambda device, free=free: Device(free))
        assert kernel.cuda_chunk(spec, "cuda:0") == chunk
    assert kernel.CUDA_MIN_CHUNK < 10**9 // 4 // kernel.split_scratch_bytes(spec) < kernel.CUDA_CHUNK


def test_unknown_layout_and_empty_chunks_are_refused() -> None:
    from biggrasp.render.heightfield import HeightField

    field = HeightField(np.zeros((8, 8), np.float32), np.ones((8, 8), np.int32), np.zeros(2), 0.01)
    with pytest.raises(ValueError, match="layout"):
        evaluate_grasps(field, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), ChameleonSpec(), layout="tiles")
    with pytest.raises(ValueError, match="chunk"):
        evaluate_grasps(field, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), ChameleonSpec(), chunk=0)
    with pytest.raises(ValueError, match="order"):
        evaluate_grasps(field, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), ChameleonSpec(), order="random")


def test_poses_must_be_g_by_3_unit_and_pointing_up() -> None:
    from biggrasp.render.heightfield import HeightField

    field = HeightField(np.zeros((8, 8), np.float32), np.ones((8, 8), np.int32), np.zeros(2), 0.01)
    up = np.array([[0.0, 0.0, 1.0]] * 3)
    for points, axes, message in ((np.zeros((1, 2)), np.zeros((1, 2)), "must both be"), (np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]), "pointing up"),
                                  (np.zeros((1, 3)), np.array([[0.0, 0.0, 2.0]]), "unit vectors"), (np.zeros((3, 3)), up + [[0, 0, 0], [0, 0, 1e-3], [0, 0, 0]], "unit vectors"),
                                  (np.zeros((3, 3)), up + [[0, 0, 0], [0.1, 0, -0.01], [0, 0, 0]], "unit vectors"), (np.zeros((3, 3)), up * [[1], [np.nan], [1]], "finite"),
                                  (np.array([[0.0, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, 0.0]]), up, "finite")):
        with pytest.raises(ValueError, match=message):
            evaluate_grasps(field, points, axes, ChameleonSpec())
    # lengths within 1e-4 of 1 are unit
    assert len(evaluate_grasps(field, np.zeros((3, 3)), up + [[0, 0, 0], [0, 0, 5e-5], [0, 0, -5e-5]], ChameleonSpec()).force_z_n) == 3


def _biggrasp(*args):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def cylinder_mesh(tmp_path_factory):
    path = tmp_path_factory.mktemp("meshes") / "cylinder_r8.stl"
    trimesh.creation.cylinder(radius=0.008, height=0.06, sections=256).export(path)
    return path


def test_grasp_command_reports_the_forces_of_one_grasp(cylinder_mesh):
    result = _biggrasp("grasp", "--mesh", str(cylinder_mesh), "--at", "0", "0", "--approach", "0", "0", "1", "--set", "step_limit_m=0.015", "--gripper", "chameleon_dhef", "--json")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    for key in ("force_vac_n", "force_wrap_n", "force_infl_n", "force_z_n", "quality", "quality_mass_centre", "direction", "step_m", "sealed",
                "holds", "weight_n", "grasp_point_m", "approach", "reached"):
        assert key in got
    expected_wrap = 0.99 * 1.0e4 * 2 * np.pi * 0.008 * 0.015
    assert got["force_wrap_n"] == pytest.approx(expected_wrap, rel=0.01)
    assert got["sealed"] and got["holds"] and got["step_m"] == pytest.approx(0.015, abs=1e-6)
    assert got["force_z_n"] == pytest.approx(got["force_vac_n"] + got["force_wrap_n"] + got["force_infl_n"], abs=1e-4)
    assert got["quality_mass_centre"] == pytest.approx(got["quality"], rel=1e-6)  # centre of a cylinder
    assert got["grasp_point_m"][2] == pytest.approx(0.06, abs=1e-5)


def test_grasp_command_tilted_approach_on_a_cylinder_side(cylinder_mesh):
    result = _biggrasp("grasp", "--mesh", str(cylinder_mesh), "--at", "0", "0", "--approach", "0.5", "0", "0.866", "--gripper", "chameleon_dhef", "--json")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    np.testing.assert_allclose(got["approach"], [0.5, 0.0, 0.866], atol=1e-3)


def test_grasp_command_on_the_bare_table_finds_no_object(cylinder_mesh):
    result = _biggrasp("grasp", "--mesh", str(cylinder_mesh), "--at", "0.1", "0.1", "--gripper", "chameleon_dhef", "--json")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert got["target"] == 0 and not got["sealed"] and not got["holds"]
    assert got["force_z_n"] == 0.0 and got["quality_mass_centre"] == 0.0
    assert "no object" in got["note"]


def test_grasp_command_loads_the_named_file_beside_a_namesake(tmp_path):
    trimesh.creation.cylinder(radius=0.008, height=0.06, sections=64).export(tmp_path / "cylinder.stl")
    trimesh.creation.box((0.02, 0.02, 0.02)).export(tmp_path / "cylinder.obj")
    result = _biggrasp("grasp", "--mesh", str(tmp_path / "cylinder.stl"), "--at", "0", "0", "--gripper", "chameleon_dhef", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["grasp_point_m"][2] == pytest.approx(0.06, abs=1e-5)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--at", "0.5", "0"], "off the 0.35 m table"),
        (["--at", "0", "0", "--gripper", "nope"], "unknown gripper 'nope'"),
        (["--at", "0", "0", "--set", "head_radius_m=0.02"], "bottom_radius_m"),
        (["--at", "0", "0", "--set", "rotation_step_rad=0.3"], "rotation_step_rad"),
        (["--at", "0", "0", "--set", "colour=red"], "colour"),
        (["--at", "0", "0", "--set", "p_in_pa"], "expected KEY=VALUE"),
        (["--at", "nan", "nan"], "finite"),
        (["--at", "0", "0", "--approach", "0", "0", "-1"], "must point up"),
        (["--at", "0", "0", "--approach", "0", "0", "0"], "must point up"),
        (["--at", "0", "0", "--set", "distance_step_m=0.00001"], "distance_step_m"),
    ],
)
def test_grasp_command_bad_input_is_one_line(cylinder_mesh, args, message):
    result = _biggrasp("grasp", "--mesh", str(cylinder_mesh), "--gripper", "chameleon_dhef", *args)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and message in errors[0], result.stderr


def test_label_command_writes_the_maps_a_picture_and_statistics(tmp_path):
    assert _biggrasp("scene", "--out", str(tmp_path / "s.json"), "--seed", "3").returncode == 0
    result = _biggrasp("label", str(tmp_path / "s.json"), "--gripper", "chameleon_dhef", "--out", str(tmp_path / "l.npz"), "--png", str(tmp_path / "l.png"), "--json")
    assert result.returncode == 0, result.stderr
    with np.load(tmp_path / "l.npz") as data:
        for name in ("direction", "grasp_point", "approach"):
            assert data[name].shape == (3, 240, 240), name
        for name in ("quality", "quality_basic", "quality_lift", "step", "mask", "force_z", "force_vac", "force_wrap", "force_infl", "holds", "weight", "target"):
            assert data[name].shape == (240, 240), name
        mask = data["mask"]
        held = data["holds"][mask].mean()
    stats = json.loads(result.stdout)["stats"]
    assert stats["summary"]["holding_share"] == pytest.approx(held, rel=1e-6)
    for row in stats["objects"]:
        assert 0 <= row["holding_share"] <= 1 and 0 <= row["sealed_share"] <= 1 and row["weight_n"] > 0
    assert (tmp_path / "l.png").stat().st_size > 10_000
    from biggrasp.record import RunRecord

    topics = {t.topic for t in RunRecord(tmp_path / "l.mcap").topics()}
    assert {"/labels/chameleon_dhef/quality", "/labels/chameleon_dhef/direction_z", "/labels/chameleon_dhef/mask", "/labels/stats"} <= topics


def test_label_command_vertical_approach(tmp_path):
    assert _biggrasp("scene", "--out", str(tmp_path / "s.json"), "--seed", "3").returncode == 0
    result = _biggrasp("label", str(tmp_path / "s.json"), "--gripper", "chameleon_dhef", "--approach", "vertical", "--out", str(tmp_path / "l.npz"), "--json")
    assert result.returncode == 0, result.stderr
    with np.load(tmp_path / "l.npz") as data:
        assert np.all(data["approach"][2][data["mask"]] == 1.0)
    bad = _biggrasp("label", str(tmp_path / "s.json"), "--gripper", "chameleon_dhef", "--approach", "sideways", "--out", str(tmp_path / "l.npz"))
    assert bad.returncode == 2 and "approach" in bad.stderr and "Traceback" not in bad.stderr


def test_grasp_command_works_on_a_saved_scene(tmp_path, builtin_scenes):
    scene = builtin_scenes[0]
    path = scene.document.save(tmp_path / "scene.json")
    top = max(scene.document.objects, key=lambda o: o.centre_of_mass_m[2])
    x, y = top.centre_of_mass_m[:2]
    result = _biggrasp("grasp", "--scene", str(path), "--at", f"{x}", f"{y}", "--gripper", "chameleon_dhef", "--json")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert got["target"] >= 1 and 0 < got["quality"] <= 1 and 0 <= got["quality_mass_centre"] <= got["quality"]
    assert abs(np.linalg.norm(got["direction"]) - 1) < 1e-5


def test_label_command_refuses_a_scene_that_does_not_parse(tmp_path):
    (tmp_path / "bad.json").write_text("{]")
    result = _biggrasp("label", str(tmp_path / "bad.json"), "--gripper", "chameleon_dhef", "--out", str(tmp_path / "l.npz"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "bad.json: not a scene document" in result.stderr
