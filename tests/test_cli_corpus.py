"""A corpus of bad input for every command: each must end in one clean line and the right exit status.

Every case is a command line a user could type with something wrong in it (a value out of range, a file that
is broken, a folder where a file belongs, a dataset another process is writing...). A case passes when the
command exits with its expected status (2 for bad input; 1 for ``dataset verify`` finding a damaged
dataset), prints exactly one ``error:`` line (for status 2), prints no traceback and no ``internal error``
line, and ends within the time limit. The tally is printed as

    corpus: N cases; clean C; tracebacks T; silently accepted S; hangs H; other O

A new command adds its cases to `CASES`. Most cases run in one long-lived server process
(``tests/cli_server.py``) through the same entry point as the ``biggrasp`` script; the few that must start
from nothing (Ray) run as their own ``python -m biggrasp.cli`` process.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from biggrasp.models import MODELS_DIR

TIME_LIMIT_S = 90.0  # a case still running after this is a hang
MIN_CASES = 150


@dataclass(frozen=True)
class Case:
    """argv with placeholders: {d} the corpus folder of prepared files, {o} a new folder for this case's output,
    {port} a TCP port that listens but is no Ray cluster."""

    argv: tuple[str, ...]
    expect: int = 2
    fresh: bool = False  # run as its own process
    contains: str | tuple[str, ...] | None = None  # a text the error line must hold (a tuple: one of them)


def c(*argv: str, expect: int = 2, fresh: bool = False, contains: str | tuple[str, ...] | None = None) -> Case:
    return Case(tuple(argv), expect, fresh, contains)


BIG = str(2**64)
INT64_MAX = str(2**63 - 1)

# the bad files prepared by the fixtures below, and a text each one's error line must hold
CONFIG_ERRORS = {
    "missing.yaml": "cannot read config file (No such file", "latin1.yaml": "config file is not UTF-8 text (byte 0xe9",
    "invalid.yaml": "not valid YAML/JSON", "list.yaml": "expected a mapping of fields, got list",
    "unknown_key.yaml": "clutter.max_objectz: Extra inputs are not permitted", "negative_count.yaml": "clutter.max_objects: Input should be greater",
    "min_over_max.yaml": "min_objects (9) must not exceed max_objects (3)", "tiny_image.yaml": "camera.width_px: Input should be greater",
    "huge_image.yaml": "camera.width_px: Input should be less", "bogus_device.yaml": "device 'bogus': expected",
    "zero_table.yaml": "clutter.table_size_m: Input should be greater", "nan_table.yaml": "table_size_m: Input should be a finite number",
    "inf_density.yaml": "density_kg_m3: Input should be a finite number", "bogus_kind.yaml": "unknown object set 'bogus'",
    "zero_scale.yaml": "every scale must be in [0.05, 10]", "invalid.json": "not valid YAML/JSON", "empty.yaml": "expected a mapping of fields",
    "huge_focal.yaml": "focal_px: Input should be less", "string_count.yaml": "max_objects: Input should be a valid integer",
    "negative_noise.yaml": "depth_noise_sigma_m: Input should be greater", "huge_int.yaml": "max_attempts_per_object: Input should be less",
}
SCENE_ERRORS = {
    "latin1.json": "scene file is not UTF-8 text (byte 0xe4", "invalid.json": "not a scene document (invalid JSON",
    "list.json": "not a scene document (format 'list'", "wrong_format.json": "format 'biggrasp.scene/0'",
    "not_rigid.json": "pose must be a rigid transform", "negative_seed.json": "seed: Input should be greater",
    "huge_seed.json": "seed: Input should be less than or equal to 9223372036854775807", "zero_table.json": "table_size_m: Input should be greater",
    "no_objects_field.json": "objects: Field required", "zero_id.json": "objects.0.id: Input should be greater",
    "bogus_object_set.json": "unknown object set 'bogus'", "missing_mesh.json": "mesh file of this scene no longer exists",
    "changed_mesh.json": "file changed since the scene was made", "bogus_builtin.json": "unknown shape 'no_such_shape'",
    "nan_pose.json": "pose.0.3: Input should be a finite number", "bad_generator_config.json": "clutter.max_objects: Input should be greater",
    "tiny_camera.json": "camera.width_px: Input should be greater", "string_camera.json": "camera: Input should be a valid dictionary",
    "huge_mass.json": "mass_kg: Input should be less", "inf_centre.json": "centre_of_mass_m.0: Input should be a finite number",
    "empty.json": "not a scene document (invalid JSON",
}

DATASET_ERRORS = {  # copies of a good dataset, each damaged in one way
    "layout_latin1": "the dataset layout is not UTF-8 text", "layout_invalid": "cannot read the dataset layout (invalid JSON",
    "layout_list": "not a biggrasp dataset layout", "layout_other_format": "dataset format 'biggrasp.dataset/0'",
    "layout_missing_field": "DatasetLayout.height: Field required", "no_scenes_store": "store scenes.zarr cannot be opened",
    "corrupt_shard": "scenes.zarr/depth: scene 1 (shard 1)", "manifest_latin1": "manifest entry of shard 0 is not UTF-8 text",
    "manifest_garbage": "manifest entry of shard 1 is not valid JSON", "spec_attribute": "spec.friction: store has 0.5, dataset.json 0.99",
    "fingerprint": "written for another layout than dataset.json holds", "missing_entry": "shard 1 (scenes 1..1): not finished",
    "array_metadata_gone": "array 'quality' is missing (no labels/chameleon_dhef.zarr/quality/zarr.json)",
    "empty_shard": "shard file scenes.zarr/depth/c/0/0/0 is empty (0 bytes)",
}
VERIFY_ONLY = {"spec_attribute", "fingerprint", "missing_entry"}  # `info` reads what it needs; `verify` checks all

GRIPPER_OPTION_NONE = "<no gripper option>"  # marks a case that must run without the gripper option its command needs
GRIPPER_OPTIONS = {"label": "--gripper", "grasp": "--gripper", "generate": "--grippers"}
DEFAULT_GRIPPER = "chameleon_dhef"


def with_gripper(case: Case) -> Case:
    """The case with ``--gripper(s) chameleon_dhef`` added where its command needs one and it names none, so each
    case fails for the reason it was written for; a case marked `GRIPPER_OPTION_NONE` runs without it."""
    option = GRIPPER_OPTIONS.get(case.argv[0])
    if GRIPPER_OPTION_NONE in case.argv:
        return Case(tuple(a for a in case.argv if a != GRIPPER_OPTION_NONE), case.expect, case.fresh, case.contains)
    if option is None or option in case.argv or len(case.argv) == 1:
        return case
    return Case((*case.argv, option, DEFAULT_GRIPPER), case.expect, case.fresh, case.contains)


CASES: list[Case] = [
    # --- the command line itself
    c("bogus-command", contains="No such command"),
    c("--no-such-flag"),
    c("dataset", "bogus"),
    c("scene", "--no-such-option", "1", "--out", "{o}/s.json"),
    c("plugins", "--json", "extra-argument"),
    c("plugins", "--bogus"),
    # --- scene
    c("scene"),
    c("scene", "--out"),
    c("scene", "--out", "{o}/s.json", "--seed", "-1"),
    c("scene", "--out", "{o}/s.json", "--seed", "abc"),
    c("scene", "--out", "{o}/s.json", "--seed", "1.5"),
    c("scene", "--out", "{o}/s.json", "--seed", str(2**63), contains="--seed"),
    c("scene", "--out", "{o}/s.json", "--seed", BIG),
    c("scene", "--out", "{o}/s.json", "--seed", "1e30"),
    c("scene", "--out", "{o}/s.json", "--seed", ""),
    c("scene", "--out", "{o}/s.json", "--seed", "nan"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/no_such_folder"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_empty", contains="holds no"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_degenerate", contains="all triangles are degenerate"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_huge", contains="largest extent 1e+30 m"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_nonmanifold", contains="shared by more than two triangles"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_nan", contains="NaN or infinite"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_millimetres", contains="meshes must be in metres"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_same_stem", contains="share a name"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_text_only", contains="holds no"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_garbage"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_open", contains="open edges"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_bad_index"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/meshes_dangling_link", contains="which does not exist"),
    c("scene", "--out", "{o}/s.json", "--objects", "", contains="expected 'builtin'"),
    c("scene", "--out", "{o}/s.json", "--objects", "{d}/scene.json"),
    c("scene", "--out", "{o}/s.json", "--scenario", "s9"),
    c("scene", "--out", "{o}/s.json", "--scenario", ""),
    *(c("scene", "--out", "{o}/s.json", "--config", f"{{d}}/configs/{name}", contains=text) for name, text in CONFIG_ERRORS.items()),
    c("scene", "--out", "{o}/s.json", "--config", "{d}/configs"),
    c("scene", "--out", "{d}/a_folder"),
    c("scene", "--out", "{d}/a_file/s.json"),
    c("scene", "--out", "/proc/biggrasp/s.json"),
    c("scene", "--out", "{o}/s.json", "--record", "{d}/a_folder"),
    c("scene", "--out", "{o}/s.mcap", contains="the same file as --out"),
    # --- render
    c("render"),
    c("render", "{d}/scene.json"),
    c("render", "{d}/missing.json", "--out", "{o}/v.npz", contains="cannot read scene file"),
    *(c("render", f"{{d}}/scenes/{name}", "--out", "{o}/v.npz", contains=text) for name, text in SCENE_ERRORS.items()),
    c("render", "{d}/scenes", "--out", "{o}/v.npz"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--size", "8"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--size", "100000"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--size", "abc"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--size", "1e400"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--noise-seed", "-1"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--noise-seed", BIG),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--device", "bogus", contains="--device"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--device", "cuda:99"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--device", ""),
    c("render", "{d}/scene.json", "--out", "{d}/a_folder", contains="is a folder"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--png", "{d}/a_folder"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--png", "/proc/biggrasp/v.png"),
    c("render", "{d}/scene.json", "--out", "/proc/biggrasp/v.npz"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--record", "{d}/a_folder"),
    c("render", "{d}/scene.json", "--out", "{d}/a_file/v.npz"),
    c("render", "{d}/scene.json", "--out", "{o}/v.json", contains="name a .npz file"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--png", "{o}/v.txt", contains="'.txt' is no picture format"),
    c("render", "{d}/scene.json", "--out", "{o}/v.npz", "--record", "{d}/scene.json", contains="the same file as the scene document"),
    # --- label
    c("label"),
    c("label", "{d}/scene.json"),
    c("label", "{d}/missing.json", "--out", "{o}/l.npz"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--approach", "sideways", contains="approach"),
    c("label", "{d}/scenes/latin1.json", "--out", "{o}/l.npz"),
    c("label", "{d}/scenes/invalid.json", "--out", "{o}/l.npz"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--gripper", "bogus", contains="unknown gripper"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "friction"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "bogus_field=1"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "friction=abc"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "friction=-1"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "friction=nan"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "p_in_pa=1e400"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--set", "=1"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--size", "8"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--size", BIG),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--device", "bogus"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--device", "cuda:7"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", GRIPPER_OPTION_NONE, contains="Missing option '--gripper'"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--metric", "bogus", contains="unknown quality metric 'bogus'"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--metric", "wrench_resistance", contains="needs wrench limits"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--metric", ""),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--gripper", "suction", "--set", "strain_limit=0", contains="strain_limit"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--gripper", "suction", "--set", "line_steps=2", contains="line_steps"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--gripper", "jaw", "--set", "grasp_depth_m=0.5", contains="grasp_depth_m"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--gripper", "jaw", "--approach", "sideways", contains="approach"),
    c("label", "{d}/scene.json", "--out", "{d}/a_folder", contains="is a folder"),
    c("label", "{d}/scene.json", "--out", "{o}/l.npz", "--png", "{o}/l", contains="no file suffix"),
    # --- grasp
    c("grasp"),
    c("grasp", "--mesh", "{d}/cylinder.stl"),
    c("grasp", "--mesh", "{d}/cylinder.stl", "--at", "0"),
    c("grasp", "--mesh", "{d}/cylinder.stl", "--at", "abc", "0"),
    c("grasp", "--mesh", "{d}/cylinder.stl", "--at", "inf", "0"),
    c("grasp", "--mesh", "{d}/cylinder.stl", "--at", "1", "1", contains="off the"),
    c("grasp", "--at", "0", "0", contains="exactly one of --mesh and --scene"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--scene", "{d}/scene.json"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/missing.stl"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/notes.txt"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/meshes_degenerate/broken.obj"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/meshes_huge/huge.obj"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--scale", "0"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--scale", "1000"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--scale", "nan"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "step_limit_m=0", contains="step_limit_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "step_limit_m=-1", contains="step_limit_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "step_limit_m=inf", contains="step_limit_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--step-mm", "15", contains="No such option"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", GRIPPER_OPTION_NONE, contains="Missing option '--gripper'"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--gripper", "suction", "--set", "cup_radius_m=0", contains="cup_radius_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--gripper", "jaw", "--set", "min_depth_m=0.5", contains="min_depth_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--gripper", "jaw", "--set", "angles=0", contains="angles"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--gripper", "bogus"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "bogus=1"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "airtight=maybe"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--device", "bogus"),
    c("grasp", "--at", "0", "0", "--scene", "{d}/scenes/latin1.json"),
    c("grasp", "--at", "0", "0", "--scene", "{d}/missing.json"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--approach", "0", "0", "-1", contains="must point up"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--approach", "0", "0", "0", contains="must point up"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--approach", "nan", "0", "1"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--approach", "1", "0"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "distance_step_m=0.00001", contains="distance_step_m"),
    c("grasp", "--at", "0", "0", "--mesh", "{d}/cylinder.stl", "--set", "approach=sideways", contains="approach"),
    # --- objects prepare
    c("objects", "prepare"),
    c("objects", "prepare", "--objects", "{d}/no_such_folder"),
    c("objects", "prepare", "--objects", "{d}/a_file"),
    c("objects", "prepare", "--objects", "builtin", "--workers", "0"),
    c("objects", "prepare", "--objects", "builtin", "--workers", "nan"),
    c("objects", "prepare", "--objects", "builtin", "--config", "{d}/configs/invalid.yaml"),
    c("objects", "prepare", "--objects", "builtin", "--config", "{d}/configs/latin1.yaml"),
    # --- generate
    c("generate"),
    c("generate", "--out", "{o}/ds"),
    c("generate", "--scenes", "2"),
    *(c("generate", "--out", "{o}/ds", "--scenes", n) for n in ("0", "-1", "abc", "1000000000000", "1.5", "nan", BIG)),
    c("generate", "--out", "{o}/ds", "--scenes", "100000000", "--config", "{d}/small.yaml", contains="are free there"),
    *(c("generate", "--out", "{o}/ds", "--scenes", "2", "--seed", s) for s in ("-1", BIG, "abc")),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--seed", INT64_MAX, contains="seeds must lie in"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--workers", "0"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--workers", "100000", contains="per core"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--shard-size", "0"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--shard-size", "100000"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", ""),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", ",,"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", "chameleon_dhef,,"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", "bogus"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", "chameleon_dhef,chameleon_dhef"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--set", "friction"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--set", "bogus=1", "--config", "{d}/small.yaml"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--set", "friction=abc", "--config", "{d}/small.yaml"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--set", "friction=inf", "--config", "{d}/small.yaml"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--set", "friction=0.5", "--grippers", "chameleon_dhef,other"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--device", "bogus"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--device", "cuda:5"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--objects", "{d}/no_such_folder"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--objects", "{d}/meshes_nonmanifold"),
    c("generate", "--out", "{d}/meshes_good/ds", "--scenes", "2", "--objects", "{d}/meshes_good", contains="lies inside the mesh folder of --objects"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--scenario", "s9"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--config", "{d}/configs/latin1.yaml"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--config", "{d}/configs/nan_table.yaml"),
    c("generate", "--out", "{d}/a_file", "--scenes", "2"),
    c("generate", "--out", "{d}/a_file/ds", "--scenes", "2"),
    c("generate", "--out", "/proc/biggrasp/ds", "--scenes", "2"),
    c("generate", "--out", "{d}/not_a_dataset", "--scenes", "2", "--config", "{d}/small.yaml", contains="not empty and not a biggrasp dataset"),
    c("generate", "--out", "{d}/ds", "--scenes", "2", "--shard-size", "1", "--config", "{d}/small.yaml", "--set", "friction=0.5",
      contains="friction: dataset has 0.99, this run 0.5"),
    c("generate", "--out", "{d}/ds", "--scenes", "3", "--shard-size", "1", "--config", "{d}/small.yaml", contains="num_scenes"),
    c("generate", "--out", "{d}/ds", "--scenes", "2", "--shard-size", "1", "--config", "{d}/small.yaml", "--append-gripper", contains="no gripper to append"),
    c("generate", "--out", "{o}/new", "--scenes", "2", "--config", "{d}/small.yaml", "--append-gripper", contains="there is none here"),
    c("generate", "--out", "{d}/locked_ds", "--scenes", "2", "--shard-size", "1", "--config", "{d}/small.yaml", contains="another biggrasp is writing this dataset"),
    *(c("generate", "--out", f"{{d}}/broken/{name}", "--scenes", "2", "--shard-size", "1", "--config", "{d}/small.yaml", contains=text)
      for name, text in DATASET_ERRORS.items() if name.startswith("layout_")),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-address", "nonsense"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--time-limit", "0"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-address", "host:99999"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-address", "127.0.0.1:1", "--config", "{d}/small.yaml", fresh=True, contains="cannot reach 127.0.0.1:1"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-address", "127.0.0.1:{port}", "--ray-timeout", "3", "--config", "{d}/small.yaml", fresh=True,
      # a Ray client that authenticates by token (Ray 2.61) refuses the silent port at once, an older one times out
      contains=("no Ray cluster answered within 3 s", "cannot connect to Ray (AuthenticationError")),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-timeout", "0"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--ray-timeout", "nan"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", GRIPPER_OPTION_NONE, contains="Missing option '--grippers'"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", "suction,jaw", "--set", "friction=0.5", contains="one gripper"),
    c("generate", "--out", "{o}/ds", "--scenes", "2", "--grippers", "jaw", "--set", "max_opening_m=-1", "--config", "{d}/small.yaml", contains="max_opening_m"),
    # --- dataset info / verify
    c("dataset", "info"),
    c("dataset", "info", "{d}/no_such_dataset"),
    c("dataset", "info", "{d}/a_folder", contains="no dataset.json"),
    c("dataset", "info", "{d}/a_file"),
    *(c("dataset", "info", f"{{d}}/broken/{name}", contains=text) for name, text in DATASET_ERRORS.items() if name not in VERIFY_ONLY),
    c("dataset", "info", "{d}/ds", "--samples", "0"),
    c("dataset", "info", "{d}/ds", "--samples", "1000"),
    c("dataset", "info", "{d}/ds", "--seed", "-1"),
    c("dataset", "info", "{d}/ds", "--seed", BIG),
    c("dataset", "info", "{d}/ds", "--png", "{d}/a_folder"),
    c("dataset", "info", "{d}/ds", "--png", "/proc/biggrasp/p.png"),
    c("dataset", "info", "{d}/ds", "--png", "{o}/p.txt", contains="'.txt' is no picture format"),
    c("dataset", "verify"),
    c("dataset", "verify", "{d}/no_such_dataset", expect=1),
    c("dataset", "verify", "{d}/a_folder", expect=1),
    *(c("dataset", "verify", f"{{d}}/broken/{name}", expect=1, contains=text) for name, text in DATASET_ERRORS.items()),
    # --- pick
    c("pick"),
    c("pick", "--out", "{o}/p", contains="Missing option '--gripper'"),
    c("pick", "--out", "{o}/p", "--gripper", "bogus", contains="unknown gripper 'bogus'"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--planner", "best", contains="unknown planner 'best'"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--planner", f"bignet:{MODELS_DIR / 'chameleon_dhef.safetensors'}",  # another gripper's model
      contains="was trained for gripper 'chameleon_dhef', not 'jaw'"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--planner", "bignet:{o}/model.safetensors", contains="no such checkpoint"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--layout", "heap", contains="choose isolated or stacked"),
    *(c("pick", "--out", "{o}/p", "--gripper", "jaw", "--rounds", n) for n in ("0", "-1", "abc", "nan", BIG)),
    *(c("pick", "--out", "{o}/p", "--gripper", "jaw", "--objects-per-round", n) for n in ("0", "21", "abc")),
    *(c("pick", "--out", "{o}/p", "--gripper", "jaw", "--workers", n) for n in ("0", "-2", "abc")),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--seed", "-1"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--seed", INT64_MAX, "--rounds", "3", contains="seeds must lie in"),
    c("pick", "--out", "{d}/a_file", "--gripper", "jaw", contains="exists and is not a folder"),
    c("pick", "--out", "/proc/biggrasp/p", "--gripper", "jaw"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--device", "bogus", contains="--device"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--objects", "{d}/no_such_folder"),
    c("pick", "--out", "{o}/p", "--gripper", "jaw", "--objects", "{d}/meshes_empty", contains="holds no"),
    c("compare", "--pick", "--out", "{o}/c", "--grippers", "jaw", "--planners", "best", contains="unknown planner 'best'"),
    c("compare", "--pick", "--out", "{o}/c", "--grippers", "jaw", "--layout", "heap", contains="choose isolated or stacked"),
    c("compare", "--pick", "--out", "{o}/c", "--grippers", "jaw", "--metric", "lift", contains="do not apply with --pick"),
    c("compare", "--pick", "--out", "{o}/c", "--grippers", "jaw", "--planners", "centroid,", contains="name at least one planner"),
    # --- compare
    c("compare"),
    c("compare", "--out", "{o}/c", contains="Missing option '--grippers'"),
    c("compare", "--out", "{o}/c", "--grippers", ""),
    c("compare", "--out", "{o}/c", "--grippers", ",,", contains="name at least one gripper"),
    c("compare", "--out", "{o}/c", "--grippers", "bogus", contains="unknown gripper 'bogus'"),
    c("compare", "--out", "{o}/c", "--grippers", "chameleon_dhef,jaw,chameleon_dhef", contains="named twice"),
    c("compare", "--out", "{o}/c", "--grippers", "suction,", contains="empty gripper name"),
    *(c("compare", "--out", "{o}/c", "--grippers", "jaw", "--scenes", n) for n in ("0", "-1", "abc", "100000", "nan", BIG)),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--seed", "-1"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--seed", BIG),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--seed", INT64_MAX, "--scenes", "3", contains="seeds must lie in"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--metric", "bogus", contains="unknown quality metric 'bogus'"),
    c("compare", "--out", "{o}/c", "--grippers", "suction,chameleon_dhef", "--metric", "wrench_resistance", contains="does not report"),
    c("compare", "--out", "{d}/a_file", "--grippers", "jaw", contains="exists and is not a folder"),
    c("compare", "--out", "{d}/a_file/c", "--grippers", "jaw"),
    c("compare", "--out", "/proc/biggrasp/c", "--grippers", "jaw"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--device", "bogus", contains="--device"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--device", "cuda"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--objects", "{d}/no_such_folder"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--objects", "{d}/meshes_empty", contains="holds no"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--scenario", "s9"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--config", "{d}/configs/invalid.yaml"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--config", "{d}/configs/min_over_max.yaml", contains="min_objects (9) must not exceed"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--settle", "bogus"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--pictures", "-1"),
    c("compare", "--out", "{o}/c", "--grippers", "jaw", "--pictures", "1000"),
    # --- train / evaluate
    c("train"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", contains="Missing option '--out'"),
    c("train", "--data", "{d}/no_such_dataset", "--gripper", "chameleon_dhef", "--out", "{o}/run", contains="no such folder"),
    c("train", "--data", "{d}/a_folder", "--gripper", "chameleon_dhef", "--out", "{o}/run", contains="no dataset.json"),
    c("train", "--data", "{d}/ds", "--gripper", "jaw", "--out", "{o}/run", contains="no gripper 'jaw' in this dataset"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--out", "{d}/a_file", contains="exists and is not a folder"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{d}/ds/run", contains="lies inside the dataset folder --data"),
    *(c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", option, value) for option, value in (("--epochs", "0"), ("--batch", "0"), ("--lr", "nan"), ("--lr", "0"), ("--seed", "-1"),
                                                           ("--seed", BIG), ("--test-fraction", "1.5"), ("--workers", "-1"), ("--max-steps", "0"))),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--device", "bogus", contains="--device 'bogus'"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--device", "cuda:7"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--network", "{d}/configs/invalid.yaml", contains="not valid YAML/JSON"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--network", "{d}/configs/missing.yaml"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--preload", "bogus", contains="--preload 'bogus'"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--noise-draw", "bogus", contains="--noise-draw 'bogus'"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--time-limit", "0"),
    c("train", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--out", "{o}/run", "--preload", "device", "--cache", contains="choose one"),
    c("export-model"),
    c("export-model", "{d}/no_such.safetensors", "--out", "{o}/models", contains="no such checkpoint"),
    c("export-model", "{d}/a_folder", "--out", "{o}/models", contains="no model.safetensors"),
    c("export-model", "{d}/a_folder", "--out", "{o}/models", "--dtype", "float8", contains="--dtype 'float8'"),
    c("export-model", "{d}/a_folder", "--out", "{o}/models", "--card-md", "{d}/a_folder"),
    c("export-model", "{d}/a_folder", "--out", "{o}/models", "--scenes", "0"),
    c("export-model", "{d}/a_folder", "--out", "{d}/ds/models", "--data", "{d}/ds", contains="lies inside the dataset folder --data"),
    c("evaluate"),
    c("evaluate", "--data", "{d}/ds", "--gripper", "bogus", contains="--gripper 'bogus': the datasets label"),
    c("evaluate", "--data", "{d}/no_such_ds", contains="not a biggrasp dataset"),
    c("evaluate", "--data", "{d}/ds", "--gripper", "jaw", "--checkpoint", "{d}/a_folder", contains="--gripper chooses a shipped model"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/no_such.safetensors", contains="no such checkpoint"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_folder", contains="no model.safetensors"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_file", contains="no checkpoint here"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_folder", "--split", "bogus", contains="--split 'bogus'"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_folder", "--batch", "0"),
    c("evaluate", "--data", "{d}/ds", "--gripper", "chameleon_dhef", "--record", "{d}/ds/e.mcap", contains="lies inside the dataset folder --data"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_folder", "--png", "{d}/a_folder"),
    c("evaluate", "--data", "{d}/ds", "--checkpoint", "{d}/a_folder", "--device", "bogus"),
    c("evaluate", "--data", "{d}/ds", "--png", "{o}/fig8.txt", contains="'.txt' is no picture format"),
    c("plan", contains="give one input"),
    c("plan", "--scene", "{d}/scene.json", contains="--planner network needs --checkpoint"),
    c("plan", "--scene", "{d}/scene.json", "--planner", "bogus", contains="--planner 'bogus'"),
    c("plan", "--scene", "{d}/scene.json", "--planner", "oracle", contains="needs --gripper"),
    c("plan", "--depth", "{d}/a_file", "--planner", "random", "--gripper", "chameleon_dhef", contains="needs --scene"),
    c("plan", "--depth", "{d}/a_file", "--checkpoint", "{d}/a_folder", contains="no model.safetensors"),
    c("plan", "--scene", "{d}/scene.json", "--depth", "{d}/a_file", contains="give one input"),
    c("plan", "--depth", "{d}/scene.json", "--gripper", "chameleon_dhef", contains="not a .npy file"),
    c("plan", "--scene", "{d}/no_such.json", "--planner", "oracle", "--gripper", "chameleon_dhef"),
    c("plan", "--scene", "{d}/scene.json", "--planner", "oracle", "--gripper", "bogus", contains="unknown gripper 'bogus'"),
    c("plan", "--scene", "{d}/scene.json", "--gripper", "bogus", contains="unknown gripper 'bogus'"),
    c("plan", "--scene", "{d}/scene.json", "--planner", "oracle", "--gripper", "chameleon_dhef", "--top", "0"),
    c("plan", "--scene", "{d}/scene.json", "--planner", "random", "--gripper", "chameleon_dhef", "--seed", "-1"),
    # --- demo
    c("demo", "--out", "{d}/a_file"),
    c("demo", "--out", "{d}/a_file/demo"),
    c("demo", "--out", "/proc/biggrasp/demo"),
    c("demo", "--out", "{o}/demo", "--scenes", "0"),
    c("demo", "--out", "{o}/demo", "--scenes", "100000"),
    c("demo", "--out", "{o}/demo", "--seed", "-1"),
    c("demo", "--out", "{o}/demo", "--seed", BIG),
    c("demo", "--out", "{o}/demo", "--seed", INT64_MAX, "--scenes", "3", contains="seeds must lie in"),
    c("demo", "--out", "{o}/demo", "--grippers", ",,", contains="name at least one gripper"),
    c("demo", "--out", "{o}/demo", "--grippers", ""),
    c("demo", "--out", "{o}/demo", "--grippers", "bogus"),
    c("demo", "--out", "{o}/demo", "--device", "bogus"),
    c("demo", "--out", "{o}/demo", "--device", "cuda"),
    c("demo", "--out", "{o}/demo", "--objects", "{d}/no_such_folder"),
    c("demo", "--out", "{o}/demo", "--scenario", "s9"),
    c("demo", "--out", "{o}/demo", "--config", "{d}/configs/invalid.yaml"),
    c("demo", "--out", "{o}/demo", "--config", "{d}/configs/latin1.yaml"),
    # --- replay
    c("replay"),
    c("replay", "{d}/missing.mcap", contains="no such run record"),
    c("replay", "{d}/records/empty.mcap", contains="is empty (0 bytes)"),
    c("replay", "{d}/records/magic_only.mcap", contains="a run record with no complete message (8 bytes, only the MCAP magic)"),
    c("replay", "{d}/a_file", contains="is not an MCAP file"),
    c("replay", "{d}/scene.json", contains="is not an MCAP file"),
    c("replay", "{d}/a_folder", contains="is a folder"),
    c("replay", "{d}/records/other_program.mcap", contains="not a biggrasp run record"),
    c("replay", "{d}/records/future.mcap", contains="record format 99 is newer"),
    c("replay", "{d}/scene.mcap", "--rows", "-1"),
    c("replay", "{d}/scene.mcap", "--rows", "abc"),
    c("replay", "{d}/scene.mcap", "--export", "{d}/a_file", contains="exists and is not a folder"),
    c("replay", "{d}/scene.mcap", "--export", "/proc/biggrasp/pictures"),
    c("replay", "{d}/scene.mcap", "--bogus"),
]
CASES = [with_gripper(case) for case in CASES]


# ---------------------------------------------------------------------------------------------- the files

LATIN1 = "clutter:\n  max_objects: 5 # d\xe9j\xe0 vu\n".encode("latin-1")

CONFIGS = {
    "latin1.yaml": LATIN1,
    "invalid.yaml": "clutter: [unclosed\n",
    "list.yaml": "- 1\n- 2\n",
    "unknown_key.yaml": "clutter:\n  max_objectz: 5\n",
    "negative_count.yaml": "clutter:\n  max_objects: -3\n",
    "min_over_max.yaml": "clutter:\n  min_objects: 9\n  max_objects: 3\n",
    "tiny_image.yaml": "camera:\n  width_px: 10\n",
    "huge_image.yaml": "camera:\n  width_px: 1000000000\n",
    "bogus_device.yaml": "device: bogus\n",
    "zero_table.yaml": "clutter:\n  table_size_m: 0\n",
    "nan_table.yaml": "clutter:\n  table_size_m: .nan\n",
    "inf_density.yaml": "objects:\n  density_kg_m3: .inf\n",
    "bogus_kind.yaml": "objects:\n  kind: bogus\n",
    "zero_scale.yaml": "objects:\n  scales: [0]\n",
    "invalid.json": "{\"clutter\": ",
    "empty.yaml": "",
    "huge_focal.yaml": "camera:\n  focal_px: 1.0e+30\n",
    "string_count.yaml": "clutter:\n  max_objects: many\n",
    "negative_noise.yaml": "camera:\n  depth_noise_sigma_m: -0.1\n",
    "huge_int.yaml": f"clutter:\n  max_attempts_per_object: {2**70}\n",
}


def _write(path: Path, data: str | bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())


def _obj(vertices, faces) -> str:
    return "".join(f"v {x} {y} {z}\n" for x, y, z in vertices) + "".join(f"f {a} {b} {c}\n" for a, b, c in faces)


TETRA_FACES = [(1, 3, 2), (1, 2, 4), (1, 4, 3), (2, 3, 4)]


def make_meshes(d: Path) -> None:
    import trimesh

    (d / "meshes_empty").mkdir()
    _write(d / "meshes_degenerate" / "broken.obj", "v 0 0 0\nv 0.01 0 0\nv 0.02 0 0\nf 1 2 3\n")  # one zero-area triangle
    _write(d / "meshes_huge" / "huge.obj", _obj([(0, 0, 0), (1e30, 0, 0), (0, 1e30, 0), (0, 0, 1e30)], TETRA_FACES))
    a = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    b = a.copy()
    b.apply_translation((0.05, 0.05, 0.0))
    two = trimesh.util.concatenate([a, b])
    two.merge_vertices()
    (d / "meshes_nonmanifold").mkdir()
    two.export(d / "meshes_nonmanifold" / "two_boxes.stl")
    _write(d / "meshes_nan" / "nan.obj", _obj([(0, 0, 0), (0.05, 0, 0), (0, "nan", 0), (0, 0, 0.05)], TETRA_FACES))
    _write(d / "meshes_millimetres" / "mm.obj", _obj([(0, 0, 0), (50, 0, 0), (0, 50, 0), (0, 0, 50)], TETRA_FACES))
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    (d / "meshes_same_stem").mkdir()
    box.export(d / "meshes_same_stem" / "cube.obj")
    box.export(d / "meshes_same_stem" / "cube.stl")
    (d / "meshes_good").mkdir()
    box.export(d / "meshes_good" / "cube.obj")
    _write(d / "meshes_text_only" / "readme.txt", "no meshes here\n")
    _write(d / "meshes_garbage" / "junk.ply", bytes(range(256)) * 4)
    open_box = trimesh.Trimesh(vertices=box.vertices, faces=box.faces[:6])  # half the faces: one large hole
    (d / "meshes_open").mkdir()
    open_box.export(d / "meshes_open" / "open.obj")
    _write(d / "meshes_bad_index" / "bad.obj", _obj([(0, 0, 0), (0.05, 0, 0), (0, 0.05, 0)], [(1, 2, 9), (1, 2, 3)]))
    trimesh.creation.cylinder(radius=0.008, height=0.04, sections=64).apply_translation((0, 0, 0.02)).export(d / "cylinder.stl")
    _write(d / "notes.txt", "not a mesh\n")
    (d / "meshes_dangling_link").mkdir()
    box.export(d / "meshes_dangling_link" / "cube.obj")
    (d / "meshes_dangling_link" / "gone.obj").symlink_to(d / "moved" / "gone.obj")


def make_scenes(d: Path) -> None:
    good = json.loads((d / "scene.json").read_text())
    folder_obj = dict(good["objects"][0])

    def variant(name: str, change) -> None:
        doc = json.loads(json.dumps(good))
        change(doc)
        _write(d / "scenes" / name, json.dumps(doc))

    _write(d / "scenes" / "latin1.json", (d / "scene.json").read_text().replace('"stacked"', '"st\xe4cked"').encode("latin-1"))
    _write(d / "scenes" / "invalid.json", "{\"format\": ")
    _write(d / "scenes" / "list.json", "[1, 2, 3]")
    _write(d / "scenes" / "empty.json", "")
    variant("wrong_format.json", lambda doc: doc.update(format="biggrasp.scene/0"))
    variant("not_rigid.json", lambda doc: doc["objects"][0]["pose"][0].__setitem__(0, 2.0))
    variant("negative_seed.json", lambda doc: doc.update(seed=-1))
    variant("huge_seed.json", lambda doc: doc.update(seed=2**64))
    variant("zero_table.json", lambda doc: doc.update(table_size_m=0))
    variant("no_objects_field.json", lambda doc: doc.pop("objects"))
    variant("zero_id.json", lambda doc: doc["objects"][0].update(id=0))
    variant("bogus_object_set.json", lambda doc: doc["object_set"].update(kind="bogus"))
    missing = {**folder_obj, "source": {"object_set": "folder", "key": str(d / "gone" / "gone.obj"), "sha256": "0" * 64, "params": {}}}
    variant("missing_mesh.json", lambda doc: doc.update(object_set={"kind": "folder", "path": str(d / "meshes_good")}, objects=[missing]))
    changed = {**folder_obj, "source": {"object_set": "folder", "key": str(d / "cylinder.stl"), "sha256": "0" * 64, "params": {}}}
    variant("changed_mesh.json", lambda doc: doc.update(object_set={"kind": "folder", "path": str(d)}, objects=[changed]))
    variant("bogus_builtin.json", lambda doc: doc["objects"][0]["source"].update(key="no_such_shape"))
    variant("nan_pose.json", lambda doc: doc["objects"][0]["pose"][0].__setitem__(3, 1234.5678))  # then made NaN below
    variant("bad_generator_config.json", lambda doc: doc["generator_config"].update(max_objects=-1))
    variant("tiny_camera.json", lambda doc: doc.update(camera={"width_px": 4, "height_px": 4}))
    variant("string_camera.json", lambda doc: doc.update(camera="wide"))
    variant("huge_mass.json", lambda doc: doc["objects"][0].update(mass_kg=1e30))
    variant("inf_centre.json", lambda doc: doc["objects"][0]["centre_of_mass_m"].__setitem__(0, 1234.5678))
    for name, literal in (("nan_pose.json", "NaN"), ("inf_centre.json", "Infinity")):  # JSON as Python writes NaN and inf
        path = d / "scenes" / name
        path.write_text(path.read_text().replace("1234.5678", literal))


def make_records(d: Path) -> None:
    """Files that `replay` must refuse: empty, the MCAP magic alone, an MCAP file another program wrote, a record of
    a newer format."""
    from mcap.writer import Writer

    _write(d / "records" / "empty.mcap", b"")
    _write(d / "records" / "magic_only.mcap", b"\x89MCAP0\r\n")
    for name, library, info in (("other_program.mcap", "some-robot-logger 2.0", {"n": 1}),
                                ("future.mcap", "biggrasp/99.0", {"format_version": 99, "command": "scene"})):
        with open(d / "records" / name, "wb") as f:
            writer = Writer(f)
            writer.start(profile="", library=library)
            schema = writer.register_schema(name="biggrasp.RunInfo", encoding="jsonschema", data=b'{"type": "object"}')
            channel = writer.register_channel(topic="/run/info", message_encoding="json", schema_id=schema)
            writer.add_message(channel, log_time=1, publish_time=1, data=json.dumps(info).encode())
            writer.finish()


def make_broken_datasets(d: Path) -> None:
    from biggrasp.data.manifest import entry_path
    from biggrasp.data.stores import shard_file

    good = d / "ds"

    def copy(name: str) -> Path:
        target = d / "broken" / name
        shutil.copytree(good, target)
        return target

    copy("layout_latin1").joinpath("dataset.json").write_bytes((good / "dataset.json").read_text().replace("stacked", "st\xe4cked").encode("latin-1"))
    copy("layout_invalid").joinpath("dataset.json").write_text("{\"format\": ")
    copy("layout_list").joinpath("dataset.json").write_text("[]")
    layout = json.loads((good / "dataset.json").read_text())
    copy("layout_other_format").joinpath("dataset.json").write_text(json.dumps({**layout, "format": "biggrasp.dataset/0"}))
    copy("layout_missing_field").joinpath("dataset.json").write_text(json.dumps({k: v for k, v in layout.items() if k != "height"}))
    shutil.rmtree(copy("no_scenes_store") / "scenes.zarr")
    target = copy("corrupt_shard")
    path = target / shard_file("scenes.zarr", "depth", 3, 1)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))
    entry_path(copy("manifest_latin1"), 0).write_bytes(b'{"shard": 0, "files": {"\xe9": 1}}')
    entry_path(copy("manifest_garbage"), 1).write_text("not json")
    target = copy("spec_attribute")
    attrs = target / "labels" / "chameleon_dhef.zarr" / "zarr.json"
    meta = json.loads(attrs.read_text())
    meta["attributes"]["spec"]["friction"] = 0.5
    attrs.write_text(json.dumps(meta))
    target = copy("fingerprint")
    entry = json.loads(entry_path(target, 0).read_text())
    entry["layout"]["gripper:chameleon_dhef"] = "0" * 64
    entry_path(target, 0).write_text(json.dumps(entry))
    entry_path(copy("missing_entry"), 1).unlink()
    (copy("array_metadata_gone") / "labels" / "chameleon_dhef.zarr" / "quality" / "zarr.json").unlink()
    (copy("empty_shard") / shard_file("scenes.zarr", "depth", 3, 0)).write_bytes(b"")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, server):
    """The prepared files: a good scene and dataset, broken copies of them, bad configs and meshes."""
    d = tmp_path_factory.mktemp("corpus")
    (d / "a_folder").mkdir()
    _write(d / "a_file", "x")
    _write(d / "small.yaml", "clutter: {min_objects: 1, max_objects: 2}\n")
    for name, text in CONFIGS.items():
        _write(d / "configs" / name, text)
    make_meshes(d)
    made = server.run(["scene", "--out", str(d / "scene.json"), "--seed", "1"])
    assert made["code"] == 0, made["stderr"]
    made = server.run(["generate", "--out", str(d / "ds"), "--grippers", DEFAULT_GRIPPER, "--scenes", "2", "--shard-size", "1", "--workers", "1",
                       "--config", str(d / "small.yaml")])
    assert made["code"] == 0, made["stderr"]
    make_scenes(d)
    make_records(d)
    make_broken_datasets(d)
    shutil.copytree(d / "ds", d / "locked_ds")
    _write(d / "not_a_dataset" / "holiday.jpg", "x")
    return d


def fill(argv: tuple[str, ...], d: Path, o: Path, port: int) -> list[str]:
    return [a.replace("{d}", str(d)).replace("{o}", str(o)).replace("{port}", str(port)) for a in argv]


def _holds(text: str, contains: str | tuple[str, ...] | None) -> bool:
    return contains is None or any(c in text for c in ((contains,) if isinstance(contains, str) else contains))


def classify(case: Case, reply: dict | None) -> str:
    """clean, traceback, silently accepted, hang or other (wrong status or not one error line)."""
    if reply is None:
        return "hang"
    text = reply["stdout"] + reply["stderr"]
    if "Traceback" in text or "internal error" in text or reply["code"] == 3:
        return "traceback"
    if reply["code"] == 0:
        return "silently accepted"
    if reply["code"] != case.expect:
        return "other"
    if case.expect == 2:
        lines = [line for line in reply["stderr"].splitlines() if line.startswith("error:")]
        if len(lines) != 1 or not _holds(lines[0], case.contains):
            return "other"
    if case.expect == 1 and ("problem(s)" not in reply["stderr"] or not _holds(reply["stderr"], case.contains)):
        return "other"
    return "clean"


def run_fresh(argv: list[str], timeout_s: float) -> dict | None:
    try:
        done = subprocess.run([sys.executable, "-m", "biggrasp.cli", *argv], capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None
    return {"code": done.returncode, "stdout": done.stdout, "stderr": done.stderr}


def test_every_bad_input_ends_in_one_clean_line(corpus, server, tmp_path):
    from biggrasp.data.lock import DatasetLock

    assert len(CASES) >= MIN_CASES
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    port = listener.getsockname()[1]
    tally: Counter = Counter()
    failures = []
    t0 = time.perf_counter()
    with DatasetLock(corpus / "locked_ds", command="the corpus test"):  # this live process holds it
        for i, case in enumerate(CASES):
            argv = fill(case.argv, corpus, tmp_path / f"case{i}", port)
            reply = run_fresh(argv, TIME_LIMIT_S) if case.fresh else server.run(argv, timeout_s=TIME_LIMIT_S, cwd=tmp_path)
            outcome = classify(case, reply)
            tally[outcome] += 1
            if outcome != "clean":
                shown = "no reply" if reply is None else f"status {reply['code']}: {(reply['stderr'] or reply['stdout']).strip()[-600:]}"
                failures.append(f"{outcome}: biggrasp {' '.join(argv)} -> {shown}")
    listener.close()
    commands = Counter(case.argv[0] if case.argv[0] != "dataset" else " ".join(case.argv[:2]) for case in CASES)
    print(f"\ncorpus: {len(CASES)} cases; clean {tally['clean']}; tracebacks {tally['traceback']}; silently accepted {tally['silently accepted']}; "
          f"hangs {tally['hang']}; other {tally['other']}; {time.perf_counter() - t0:.1f} s; per command {dict(commands)}")
    assert not failures, "\n".join(failures)


def test_the_corpus_covers_every_command():
    from typer.main import get_command

    from biggrasp.cli.main import app

    root = get_command(app)
    names = {name for name, cmd in root.commands.items() if not hasattr(cmd, "commands")}
    names |= {f"{name} {sub}" for name, cmd in root.commands.items() if hasattr(cmd, "commands") for sub in cmd.commands}
    covered = {case.argv[0] if case.argv[0] not in ("dataset", "objects") else " ".join(case.argv[:2]) for case in CASES}
    assert names <= covered, f"commands without bad-input cases: {sorted(names - covered)}"
