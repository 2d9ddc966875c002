"""Loading mesh files (`biggrasp.objects.mesh_io.load_mesh`): good files, refusals, logged repairs, real meshes."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from biggrasp.errors import MeshError
from biggrasp.objects.mesh_io import load_mesh

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
MANIFEST = MESHES / "manifest.json"
BOX_EXTENTS_M = (0.05, 0.04, 0.03)
BOX_VOLUME_M3 = math.prod(BOX_EXTENTS_M)
LOGGER = "biggrasp.objects.mesh_io"


def box() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=BOX_EXTENTS_M)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """A plain OBJ with exactly these vertices and (0-based) faces, nothing merged or reordered."""
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(vertices, dtype=np.float64)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces)]
    path.write_text("\n".join(lines) + "\n")
    return path


def box_without_one_face(tmp_path: Path) -> Path:
    mesh = box()
    return write_obj(tmp_path / "open_box.obj", mesh.vertices, mesh.faces[1:])


def inside_out_box(tmp_path: Path) -> Path:
    mesh = box()
    return write_obj(tmp_path / "inside_out.obj", mesh.vertices, mesh.faces[:, ::-1])


def repairs(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER and r.levelno == logging.WARNING]


def assert_refused(path: Path, *reasons: str, **kwargs) -> str:
    """load_mesh raises MeshError naming the file and containing one of `reasons`; returns the message."""
    with pytest.raises(MeshError) as info:
        load_mesh(path, **kwargs)
    message = str(info.value)
    assert path.name in message
    assert any(reason in message for reason in reasons), message
    return message


# --------------------------------------------------------------------------------------------
# good files
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_exported_box_loads_watertight_with_its_volume(tmp_path, caplog, suffix) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    path = tmp_path / f"box{suffix}"
    box().export(path)
    mesh = load_mesh(path)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(BOX_VOLUME_M3, rel=1e-6)  # STL and PLY store float32
    np.testing.assert_allclose(mesh.extents, BOX_EXTENTS_M, rtol=1e-6)
    assert repairs(caplog) == []


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_exported_icosphere_loads_watertight_with_its_volume(tmp_path, suffix) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    path = tmp_path / f"sphere{suffix}"
    sphere.export(path)
    mesh = load_mesh(path)
    assert mesh.is_watertight
    assert len(mesh.faces) == len(sphere.faces)
    assert mesh.volume == pytest.approx(sphere.volume, rel=1e-6)


def test_upper_case_suffix_is_accepted(tmp_path) -> None:
    path = tmp_path / "BOX.OBJ"
    box().export(path, file_type="obj")
    assert load_mesh(path).volume == pytest.approx(BOX_VOLUME_M3)


# --------------------------------------------------------------------------------------------
# refusals: each names the file and the reason
# --------------------------------------------------------------------------------------------


def test_missing_file_is_refused(tmp_path) -> None:
    assert_refused(tmp_path / "absent.obj", "no such mesh file")


def test_directory_is_refused_as_missing_file(tmp_path) -> None:
    (tmp_path / "folder.obj").mkdir()
    assert_refused(tmp_path / "folder.obj", "no such mesh file")


@pytest.mark.parametrize("suffix", [".off", ".txt"])
def test_unsupported_suffix_is_refused(tmp_path, suffix) -> None:
    path = tmp_path / f"box{suffix}"
    if suffix == ".off":
        box().export(path)
    else:
        path.write_text("a box, described in words\n")
    message = assert_refused(path, "unsupported mesh format")
    assert suffix in message and ".obj" in message  # says what came and what is accepted


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_garbage_bytes_are_refused(tmp_path, suffix) -> None:
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(np.random.default_rng(7).bytes(3000))
    assert_refused(path, "cannot be parsed", "no triangles")


@pytest.mark.parametrize("suffix", [".obj", ".stl"])
def test_text_without_triangles_is_refused(tmp_path, suffix) -> None:
    path = tmp_path / f"prose{suffix}"
    path.write_text("hello world\nthis is not a mesh\n")
    assert_refused(path, "no triangles", "cannot be parsed")


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_empty_file_is_refused_as_empty(tmp_path, suffix) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    assert_refused(path, "the file is empty (0 bytes)")


def test_a_binary_stl_cut_short_is_named_as_such(tmp_path) -> None:
    path = tmp_path / "cut.stl"
    box().export(path)  # binary: 84 + 50 * 12 bytes
    whole = path.read_bytes()
    assert len(whole) == 684
    path.write_bytes(whole[:342])
    assert_refused(path, "its binary STL header declares 12 triangles (684 bytes) but the file has 342 bytes (cut short, or not an STL file)")
    path.write_bytes(b"not a mesh at all")
    assert_refused(path, "17 bytes, shorter than a binary STL's 84-byte header, and no ASCII STL")


def test_an_ascii_stl_cut_short_is_named_as_such(tmp_path) -> None:
    path = tmp_path / "cut_ascii.stl"
    text = trimesh.exchange.stl.export_stl_ascii(box())
    path.write_text(text[: len(text) // 2])
    assert_refused(path, "an ASCII STL without its closing 'endsolid' line (cut short)")


def test_a_folder_with_a_cut_stl_is_refused_by_the_cli_naming_the_file(tmp_path, capsys) -> None:
    from biggrasp.cli.main import run

    (tmp_path / "meshes").mkdir()
    path = tmp_path / "meshes" / "cut.stl"
    box().export(path)
    path.write_bytes(path.read_bytes()[:500])
    assert run(["scene", "--out", str(tmp_path / "s.json"), "--objects", str(tmp_path / "meshes"), "--settle", "none"]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}: contains no triangles: its binary STL header declares 12 triangles (684 bytes) but the file has 500 bytes" in err
    assert err.count("error:") == 1 and not (tmp_path / "s.json").exists()


def test_obj_with_only_vertices_is_refused(tmp_path) -> None:
    path = tmp_path / "points.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in box().vertices))
    assert_refused(path, "no triangles")


def test_face_index_out_of_range_is_refused(tmp_path) -> None:
    path = tmp_path / "dangling.obj"
    path.write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\nf 1 2 9\n")
    assert_refused(path, "cannot be parsed")


@pytest.mark.parametrize("bad", ["nan", "inf"])
def test_non_finite_vertex_is_refused(tmp_path, bad) -> None:
    mesh = box()
    vertices = mesh.vertices.copy()
    vertices[3, 1] = float(bad)
    path = write_obj(tmp_path / f"{bad}_vertex.obj", vertices, mesh.faces)
    assert bad in path.read_text()
    message = assert_refused(path, "NaN or infinite")
    assert "1 vertices" in message


def test_mesh_in_millimetres_is_refused(tmp_path) -> None:
    path = tmp_path / "millimetres.obj"
    trimesh.creation.box(extents=(100.0, 80.0, 60.0)).export(path)
    message = assert_refused(path, "metres")
    assert "100" in message  # the extent that was found


def test_tiny_mesh_is_refused(tmp_path) -> None:
    path = tmp_path / "tiny.obj"
    trimesh.creation.box(extents=(1e-4, 1e-4, 1e-4)).export(path)
    message = assert_refused(path, "metres")
    assert "0.0001" in message


@pytest.mark.parametrize("repair", [True, False])
def test_large_hole_is_refused_as_not_watertight(tmp_path, repair) -> None:
    # A cylinder with its whole side wall removed: two separate caps, two 32-edge open loops.
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    caps = np.abs(cylinder.triangles_center[:, 2]) > 0.02
    assert 0 < caps.sum() < len(cylinder.faces)
    path = write_obj(tmp_path / "hollow_tube.obj", cylinder.vertices, cylinder.faces[caps])
    message = assert_refused(path, "not watertight", repair=repair)
    assert "64 open edges" in message


def test_flat_double_sided_sheet_is_refused_as_enclosing_no_volume(tmp_path) -> None:
    # Two triangles sharing all three edges: closed by the edge count, but encloses nothing.
    path = tmp_path / "sheet.obj"
    path.write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\nf 1 3 2\n")
    with np.errstate(invalid="ignore"):  # trimesh divides by the zero volume for the centre of mass
        assert_refused(path, "encloses no volume")


def test_obj_with_latin1_comment_loads(tmp_path) -> None:
    path = tmp_path / "latin1.obj"
    path.write_bytes("# Modèle exporté\n".encode("latin-1") + box().export(file_type="obj").encode())
    assert load_mesh(path).volume == pytest.approx(BOX_VOLUME_M3)


# --------------------------------------------------------------------------------------------
# logged repairs, and the same defects refused without repair
# --------------------------------------------------------------------------------------------


def test_missing_face_is_filled_and_logged(tmp_path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    path = box_without_one_face(tmp_path)
    mesh = load_mesh(path)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(BOX_VOLUME_M3)
    (message,) = repairs(caplog)
    assert path.name in message and "repaired" in message and "filled holes" in message


def test_missing_face_is_refused_without_repair(tmp_path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    message = assert_refused(box_without_one_face(tmp_path), "not watertight", repair=False)
    assert "3 open edges" in message and "hole filling" not in message
    assert repairs(caplog) == []


def test_inverted_winding_is_inverted_and_logged(tmp_path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    path = inside_out_box(tmp_path)
    mesh = load_mesh(path)
    assert mesh.volume == pytest.approx(BOX_VOLUME_M3)
    (message,) = repairs(caplog)
    assert path.name in message and "repaired" in message and "inverted" in message


def test_inverted_winding_is_refused_without_repair(tmp_path) -> None:
    assert_refused(inside_out_box(tmp_path), "faces point inwards", repair=False)


def test_one_flipped_face_is_made_consistent_and_logged(tmp_path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    mesh = box()
    faces = mesh.faces.copy()
    faces[0] = faces[0, ::-1]
    path = write_obj(tmp_path / "one_flipped.obj", mesh.vertices, faces)
    loaded = load_mesh(path)
    assert loaded.is_winding_consistent
    assert loaded.volume == pytest.approx(BOX_VOLUME_M3)
    messages = repairs(caplog)
    assert messages and all("repaired" in m and path.name in m for m in messages)
    assert any("winding consistent" in m for m in messages)


def test_one_flipped_face_is_refused_without_repair(tmp_path) -> None:
    mesh = box()
    faces = mesh.faces.copy()
    faces[0] = faces[0, ::-1]
    path = write_obj(tmp_path / "one_flipped.obj", mesh.vertices, faces)
    assert_refused(path, "inconsistent face winding", repair=False)


# --------------------------------------------------------------------------------------------
# the shared real meshes (YCB household, Dex-Net / EGAD adversarial)
# --------------------------------------------------------------------------------------------


def manifest_entries() -> list:
    if not MANIFEST.is_file():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"shared meshes not found: no {MANIFEST}"))]
    entries = json.loads(MANIFEST.read_text())
    return [pytest.param(entry, id=entry["name"]) for entry in entries]


def test_manifest_lists_all_43_shared_meshes() -> None:
    if not MANIFEST.is_file():
        pytest.skip(f"shared meshes not found: no {MANIFEST}")
    entries = json.loads(MANIFEST.read_text())
    on_disk = sorted(str(p.relative_to(MESHES)) for p in MESHES.glob("*/*.obj"))
    assert sorted(e["file"] for e in entries) == on_disk
    assert len(on_disk) == 43


@pytest.mark.parametrize("entry", manifest_entries())
def test_shared_mesh_loads_watertight_with_manifest_volume(entry, caplog) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    mesh = load_mesh(MESHES / entry["file"])
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(entry["volume_m3"], rel=0.01)
    np.testing.assert_allclose(mesh.extents, entry["extents_m"], atol=1e-4)  # manifest rounds to 0.1 mm
    assert repairs(caplog) == []  # every shared mesh is clean as shipped


def test_absurd_size_is_reported_as_wrong_units_not_as_degenerate(tmp_path) -> None:
    # 1e30 m vertices: merging them (rounded to 1e-8 m integers) would overflow and collapse every triangle
    tetra = np.array([[0, 0, 0], [1e30, 0, 0], [0, 1e30, 0], [0, 0, 1e30]], dtype=np.float64)
    path = write_obj(tmp_path / "huge.obj", tetra, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    message = assert_refused(path, "largest extent 1e+30 m is outside")
    assert "degenerate" not in message


def test_non_manifold_mesh_names_its_shared_edges_not_open_ones(tmp_path) -> None:
    # two boxes touching along one edge: that edge has four triangles, no edge is open
    a = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    b = a.copy()
    b.apply_translation((0.05, 0.05, 0.0))
    two = trimesh.util.concatenate([a, b])
    two.merge_vertices()
    path = tmp_path / "two_boxes.stl"
    two.export(path)
    message = assert_refused(path, "not a closed manifold surface")
    assert "1 edge is shared by more than two triangles" in message and "0 open edges" not in message
