"""The outside gripper of examples/plugins/gecko_pad: its kernel against its reference and closed forms, and
docs/writing-a-gripper-plugin.md run from an empty folder: the plugin built from the page's files, installed
from outside the repository, and every command and snippet of the page run with it."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "plugins" / "gecko_pad"
DOC = REPO / "docs" / "writing-a-gripper-plugin.md"
sys.path.insert(0, str(EXAMPLE))

from biggrasp_gecko_pad.kernel import evaluate_pads  # noqa: E402
from biggrasp_gecko_pad.reference import evaluate_pads_reference  # noqa: E402
from biggrasp_gecko_pad.spec import GeckoPadSpec  # noqa: E402

from biggrasp.grasps import GraspPoses  # noqa: E402
from pad_scenes import BOX_HALF_M, box, field_of, plate  # noqa: E402

SPEC = GeckoPadSpec()


def pads(field, points, approach, spec=SPEC):
    poses = GraspPoses.from_approach(np.atleast_2d(points), np.atleast_2d(approach))
    kernel = evaluate_pads(field, poses.position, poses.rotation, spec)
    reference = evaluate_pads_reference(field, poses.position, poses.rotation, spec)
    for name in ("target", "fraction", "rest_m"):
        assert np.array_equal(getattr(kernel, name), getattr(reference, name)), name
    return kernel


def test_kernel_matches_reference_on_random_clutter():
    rng = np.random.default_rng(3)
    slab = trimesh.creation.box((0.06, 0.06, 0.01))
    meshes = [(slab, np.array([[1, 0, 0, -0.07], [0, 1, 0, -0.07], [0, 0, 1, 0.005], [0, 0, 0, 1.0]]))]  # a level face the pad lies flat on
    for k in range(8):
        m = trimesh.creation.box(rng.uniform(0.01, 0.06, 3)) if k % 2 else trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.01, 0.04))
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        T[:2, 3] = rng.uniform(-0.05, 0.05, 2)
        T[2, 3] = -(m.vertices @ T[:3, :3].T)[:, 2].min()
        meshes.append((m, T))
    field = field_of(meshes, half_m=0.1)
    xy = np.r_[rng.uniform(-0.08, -0.06, (20, 2)), rng.uniform(-0.05, 0.05, (100, 2))]
    h, _ = field.sample(xy)
    tilt, heading = rng.uniform(0.0, 0.7, 120), rng.uniform(0.0, 2 * np.pi, 120)
    axes = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    axes[:60] = (0.0, 0.0, 1.0)
    contacts = pads(field, np.c_[xy, h], axes)
    assert 0 < (contacts.fraction == 1).sum() < len(xy) and (contacts.fraction == 0).any()


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_a_pad_on_a_flat_plate_touches_with_its_whole_face(tilt_deg):
    field, centre, normal = plate(tilt_deg)
    contacts = pads(field, centre, normal)
    assert contacts.fraction[0] == 1.0 and contacts.target[0] == 1 and abs(contacts.rest_m[0]) < 1e-4


def test_a_pad_half_over_a_box_edge_touches_with_half_its_face():
    contacts = pads(box(), [BOX_HALF_M - 0.001, 0.0, 2 * BOX_HALF_M], [0.0, 0.0, 1.0])  # the centre 1 mm inside the edge
    n = SPEC.samples
    assert contacts.fraction[0] == pytest.approx(((n + 1) // 2) * n / n**2)  # the grid's columns up to the centre's


# ---------------------------------------------------------------------------------------------- the page, run


def blocks(text: str) -> list[tuple[str, str, str]]:
    """(language, file name or '', body) of every fenced block of the page."""
    found = re.findall(r"^```(\w*)([^\n]*)\n(.*?)^```", text, flags=re.M | re.S)
    out = []
    for lang, info, body in found:
        name = re.search(r"file=(\S+)", info)
        out.append((lang, name.group(1) if name else "", body))
    return out


def test_the_pages_files_are_the_example_plugin():
    every = blocks(DOC.read_text())
    assert len(every) == DOC.read_text().count("\n```") // 2 + (DOC.read_text().startswith("```"))
    assert all(name or lang in ("bash", "python") for lang, name, _ in every), "every block is a file, a command or a snippet the test runs"
    files = [(name, body) for lang, name, body in every if name]
    shipped = sorted(str(p.relative_to(EXAMPLE)) for p in [*EXAMPLE.glob("*.toml"), *EXAMPLE.glob("biggrasp_gecko_pad/*.py")])
    assert sorted(name for name, _ in files) == shipped
    for name, body in files:
        assert body == (EXAMPLE / name).read_text(), f"{name}: the page and examples/plugins/gecko_pad differ"


@pytest.mark.slow
def test_the_page_from_an_empty_folder_to_a_dataset(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "PYTHONPATH": str(site), "COLUMNS": "250"}  # wide enough that tables show whole names
    ran = []
    for lang, name, body in blocks(DOC.read_text()):
        if name:
            path = tmp_path / "gecko_pad" / name
            assert path.parent.is_dir(), f"{name}: the page makes its folder first"
            path.write_text(body)
        elif lang == "bash":
            for line in body.strip().splitlines():
                argv = shlex.split(line)
                if argv[0] == "mkdir":
                    subprocess.run(argv, cwd=tmp_path, check=True)
                    continue
                if argv[:2] == ["pip", "install"]:  # into a private folder, not the test's own environment
                    argv = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(site), *argv[2:]]
                else:
                    assert argv[0] == "biggrasp", line
                    argv = [sys.executable, "-m", "biggrasp.cli", *argv[1:]]
                done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=900)
                assert done.returncode == 0, f"{line}: {done.stderr}"
                ran.append((line, done.stdout))
        elif lang == "python":
            done = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300)
            assert done.returncode == 0, done.stderr
            ran.append(("python", done.stdout))
    outputs = dict(ran)
    assert "gecko_pad" in outputs["biggrasp plugins"] and "biggrasp-gecko-pad" in outputs["biggrasp plugins"]
    assert "quality: wrench_resistance" in outputs["biggrasp label scene.json --gripper gecko_pad --out labels.npz --png labels.png"]
    assert (tmp_path / "labels.png").stat().st_size > 10_000
    with np.load(tmp_path / "labels.npz") as labels:
        assert labels["approach"].shape == (3, 240, 240) and labels["quality"].max() > 0
    assert "['approach', 'contact', 'quality'] float16" in outputs["python"]
    assert (tmp_path / "compared" / "report.md").is_file()
