"""Planning: a depth image to ranked grasps in image, camera, world and robot frames, for the network and
the label planners (oracle, random, centroid); bad depth images refused, an empty one gives no grasp."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from biggrasp.cli.main import run as cli_run
from biggrasp.errors import NetworkError
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.checkpoint import save_checkpoint
from biggrasp.network.plan import depth_view, plan_network
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.robots.iiwa14 import RobotPlacement

GRIPPER = "chameleon_dhef"
SLIM = BigNetConfig(encoder_channels=(16, 8, 8))


@pytest.fixture(scope="module")
def files(tmp_path_factory, registry) -> dict[str, Path]:
    """A 64 x 64 px scene document and a (random-weight) slim chameleon checkpoint."""
    d = tmp_path_factory.mktemp("plan")
    config = d / "pipeline.json"
    config.write_text(json.dumps({"objects": {"kind": "builtin", "cache_dir": str(d / "cache")},
                                  "clutter": {"table_size_m": 0.15, "min_objects": 2, "max_objects": 3},
                                  "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0}, "settle": {"engine": "none"}}))
    assert cli_run(["scene", "--out", str(d / "scene.json"), "--config", str(config), "--seed", "2"]) == 0
    torch.manual_seed(0)
    model = bignet(GRIPPER, registry=registry, config=SLIM, seed=1)
    save_checkpoint(d / "net", model.eval())
    save_checkpoint(d / "jaw", bignet("jaw", registry=registry, config=SLIM).eval())
    return {"scene": d / "scene.json", "checkpoint": d / "net.safetensors", "jaw": d / "jaw.safetensors", "config": config, "dir": d}


def _plan(capsys, *argv: str) -> dict:
    capsys.readouterr()
    assert cli_run(["plan", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_network_grasps_agree_across_frames(files, capsys):
    result = _plan(capsys, "--scene", str(files["scene"]), "--checkpoint", str(files["checkpoint"]), "--top", "4")
    assert result["planner"] == "network" and 1 <= len(result["grasps"]) <= 4
    T_wc = np.array(result["T_world_camera"])
    base = np.array(RobotPlacement().base_xyz_m)
    scores = [g["score"] for g in result["grasps"]]
    assert scores == sorted(scores, reverse=True)
    for g in result["grasps"]:
        p_w, p_c, p_r = (np.array(g[frame]["p"]) for frame in ("world", "camera", "robot"))
        d_w, d_c = np.array(g["world"]["d"]), np.array(g["camera"]["d"])
        assert np.allclose(T_wc[:3, :3] @ p_c + T_wc[:3, 3], p_w, atol=1e-5)
        assert np.allclose(T_wc[:3, :3] @ d_c, d_w, atol=1e-5) and np.linalg.norm(d_w) == pytest.approx(1.0, abs=1e-5)
        assert np.allclose(p_r, p_w - base, atol=1e-6)  # the default base stands at (-0.6, 0, 0), unrotated
        assert p_c[2] == pytest.approx(g["image"]["depth_m"], abs=1e-5)  # the point lies on the pixel's ray at its depth
        K = np.array([[140.0, 0, 31.5], [0, 140.0, 31.5], [0, 0, 1]])
        u, v = (K @ p_c)[:2] / p_c[2]
        assert (u, v) == pytest.approx((g["image"]["u"], g["image"]["v"]), abs=1e-3)
        assert 0.0 <= g["q"] <= 1.0 and 0.0 <= g["s_m"] <= 0.05


def test_the_depth_approach_keeps_the_networks_pixels_and_steps_and_gives_both_directions(files, capsys):
    scene = ["--scene", str(files["scene"]), "--checkpoint", str(files["checkpoint"]), "--top", "3"]
    network = _plan(capsys, *scene, "--approach", "network")
    depth = _plan(capsys, *scene, "--approach", "depth")
    assert network["approach"] == "network" and depth["approach"] == "depth" and _plan(capsys, *scene)["approach"] == "depth"  # the default
    assert len(depth["grasps"]) == len(network["grasps"]) >= 1
    T_wc = np.array(depth["T_world_camera"])
    for n, d in zip(network["grasps"], depth["grasps"]):
        assert (d["image"]["u"], d["image"]["v"], d["s_m"], d["q"]) == (n["image"]["u"], n["image"]["v"], n["s_m"], n["q"])
        assert d["world"]["p"] == n["world"]["p"] and d["world"]["d_network"] == n["world"]["d"] and "d_network" not in n["world"]
        d_w = np.array(d["world"]["d"])
        assert np.linalg.norm(d_w) == pytest.approx(1.0, abs=1e-5) and d_w[2] >= 0.5 - 1e-6  # tilted at most 60 deg
        assert np.allclose(T_wc[:3, :3] @ np.array(d["camera"]["d"]), d_w, atol=1e-5)


def test_label_planners_share_the_interface(files, capsys):
    oracle = _plan(capsys, "--scene", str(files["scene"]), "--planner", "oracle", "--gripper", GRIPPER, "--top", "3")
    assert len(oracle["grasps"]) >= 1
    for planner in ("random", "centroid"):
        result = _plan(capsys, "--scene", str(files["scene"]), "--planner", planner, "--gripper", GRIPPER, "--seed", "4")
        (g,) = result["grasps"]
        assert set(g) == set(oracle["grasps"][0]) and g["world"]["p"][2] > 0.0  # on an object, above the table


def test_a_jaws_grasps_carry_the_axis_its_fingers_close_along_and_the_opening(files, capsys):
    """The jaw's yaw and width are part of its grasp: the oracle's and the baselines' at the labels' values there,
    the network's at its maps' peak; a pad's grasp has neither (its rotation about d is free)."""
    from biggrasp.plugin_manager import load_registry

    scene = ["--scene", str(files["scene"])]
    results = {planner: _plan(capsys, *scene, "--planner", planner, "--gripper", "jaw", "--top", "3", "--seed", "4")
               for planner in ("oracle", "random", "centroid")}
    results["network"] = _plan(capsys, *scene, "--checkpoint", str(files["jaw"]), "--top", "3")
    T_wc = np.array(results["oracle"]["T_world_camera"])
    registry = load_registry()
    definition = registry.gripper("jaw")
    spec = definition.spec_model.parse({})
    for planner, result in results.items():
        assert result["grasps"], planner
        for g in result["grasps"]:
            x_w, x_c, x_r = (np.array(g[f]["x"]) for f in ("world", "camera", "robot"))
            d_w = np.array(g["world"]["d"])
            assert np.linalg.norm(x_w) == pytest.approx(1.0, abs=1e-5) and abs(float(x_w @ d_w)) < 1e-5
            assert np.allclose(T_wc[:3, :3] @ x_c, x_w, atol=1e-5) and np.allclose(x_r, x_w, atol=1e-6)  # the base is unrotated
            assert 0.0 <= g["width_m"] <= spec.max_opening_m + 1e-6
    # the oracle's yaw and width are the labels' at its pixels: x = (cos phi, sin phi, 0) for the top-down approach
    from biggrasp.labelling import label_view, make_contact_model
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.scene.document import SceneDocument

    document = SceneDocument.load(files["scene"])
    pipeline = ScenePipeline(PipelineConfig.parse({"objects": document.object_set, "clutter": {**document.generator_config},
                                                   "camera": document.camera_config().model_dump(), "settle": {"engine": "none"}}), registry)
    sc = pipeline.resolve(document)
    view = pipeline.render(sc)
    labels = label_view(definition, make_contact_model(definition, spec, "cpu"), view, sc, None)
    for g in results["oracle"]["grasps"]:
        u, v = g["image"]["u"], g["image"]["v"]
        phi = 0.5 * np.arctan2(labels.maps["sin2phi"][v, u], labels.maps["cos2phi"][v, u])
        x = np.array(g["world"]["x"])
        assert abs(abs(float(x @ [np.cos(phi), np.sin(phi), 0.0])) - 1.0) < 1e-4  # either sense: the jaw is symmetric
        assert g["width_m"] == pytest.approx(float(labels.maps["width"][v, u]), abs=1e-6)
    pad = _plan(capsys, *scene, "--planner", "oracle", "--gripper", GRIPPER, "--top", "2")
    assert all("x" not in g["world"] and "width_m" not in g for g in pad["grasps"])


def test_reach_checks_each_grasp_as_the_picking_simulation_plans_it(files, capsys):
    """`plan --reach`: with --scene the motions of an attempt on that pile (`PickSimulation.plan`, the same
    answer for every grasp), with --depth the kinematics alone; a point beyond the arm is unreachable."""
    from biggrasp.executor import Grasp
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.robots.motion import UNREACHABLE, MotionFailure
    from biggrasp.scene.document import SceneDocument
    from biggrasp.sim.benchmark import make_executor
    from biggrasp.sim.pick import PickSimulation
    from biggrasp.sim.reach import ArmReach

    registry = load_registry()
    document = SceneDocument.load(files["scene"])
    pipeline = ScenePipeline(PipelineConfig.parse({"objects": document.object_set, "clutter": {**document.generator_config},
                                                   "camera": document.camera_config().model_dump(), "settle": {"engine": "none"}}), registry)
    sc = pipeline.resolve(document)
    for gripper in ("jaw", GRIPPER):
        result = _plan(capsys, "--scene", str(files["scene"]), "--planner", "oracle", "--gripper", gripper, "--top", "6", "--reach")
        assert result["reach"] == "kinematics and collisions" and result["grasps"]
        definition = registry.gripper(gripper)
        executor = make_executor(definition, definition.spec_model.parse({}))
        sim = PickSimulation(sc, pipeline.collision_parts, executor)
        view = pipeline.render(sc)
        for g in result["grasps"]:
            u, v = g["image"]["u"], g["image"]["v"]
            closing = np.array(g["world"]["x"]) if "x" in g["world"] else None
            grasp = Grasp(point=np.array(g["world"]["p"]), approach=np.array(g["world"]["d"]), depth_m=g["s_m"],
                          object_id=int(view.object_ids[v, u]), closing_axis=closing)
            planned = sim.plan(grasp)
            expected = {"reachable": not isinstance(planned, MotionFailure), **({"reason": planned.reason, "stage": planned.stage, "detail": planned.detail}
                        if isinstance(planned, MotionFailure) else {"reason": None, "stage": None, "detail": None})}
            assert g["motion"] == expected
    # a depth image alone: the kinematics
    np.save(files["dir"] / "scene_depth.npy", view.depth)
    result = _plan(capsys, "--depth", str(files["dir"] / "scene_depth.npy"), "--checkpoint", str(files["checkpoint"]),
                   "--config", str(files["config"]), "--reach")
    assert result["reach"] == "kinematics" and all(isinstance(g["motion"]["reachable"], bool) for g in result["grasps"])
    far = ArmReach(executor.tool).check(np.array([1.2, 0.0, 0.05]), np.array([0.0, 0.0, 1.0]))  # 1.8 m from the base
    assert isinstance(far, MotionFailure) and far.reason == UNREACHABLE and far.stage == "pre-grasp"
    near = ArmReach(executor.tool).check(np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 1.0]))
    assert not isinstance(near, MotionFailure)


def test_an_empty_table_gives_no_grasp(files, registry, capsys):
    camera = overhead_camera(CameraConfig(), 0.35)
    table = np.full((240, 240), camera.T_world_camera[2, 3], np.float32)  # every pixel on the table plane
    view = depth_view(table, camera)
    assert not view.mask.any()
    model = bignet(GRIPPER, registry=registry, config=SLIM).eval()
    assert plan_network(model, view, RobotPlacement().base_T(), top=5) == []
    np.save(files["dir"] / "table.npy", table)
    capsys.readouterr()
    assert cli_run(["plan", "--depth", str(files["dir"] / "table.npy"), "--checkpoint", str(files["checkpoint"])]) == 0
    assert "no grasp" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("depth", "message"),
    [
        (np.full((240, 240), np.nan, np.float32), "57600 NaN or infinite pixels"),
        (np.zeros((240, 240), np.int32), "float32 or float64"),
        (np.zeros((100, 120), np.float32), r"shape \(100, 120\); the camera takes 240 x 240"),
        (-np.ones((240, 240), np.float32), "negative pixels"),
        ([[0.5]], "NumPy array"),
    ],
)
def test_bad_depth_images_are_refused(depth, message):
    with pytest.raises(NetworkError, match=message):
        depth_view(depth, overhead_camera(CameraConfig(), 0.35))


def test_a_depth_in_millimetres_or_without_any_return_is_refused_not_planned_as_an_empty_table(files, capsys):
    camera = overhead_camera(CameraConfig(), 0.35)
    table_m = camera.T_world_camera[2, 3]
    pile = np.full((240, 240), table_m, np.float32)
    pile[100:140, 100:140] = table_m - 0.05  # a 5 cm block on the table
    assert depth_view(pile, camera).mask.sum() == 1600
    with pytest.raises(NetworkError, match="57600 of 57600 returns lie beyond twice the table's distance.*must be in metres"):
        depth_view(pile * 1000, camera)
    holes = pile.copy()
    holes[:, :150] = 0  # no return over most of the image: the rest still counts
    with pytest.raises(NetworkError, match="of 21600 returns lie beyond twice"):
        depth_view(holes * 1000, camera)
    spikes = pile.copy()
    spikes[::10, ::10] = 50.0  # a few far returns (reflections) in metres: planned as before
    assert depth_view(spikes, camera).mask.sum() > 1000
    cases = [(pile * 1000, "must be in metres (a depth in millimetres divided by 1000)"),
             (np.zeros((240, 240), np.float32), "depth has no return: all 57600 pixels are 0")]
    for k, (depth, message) in enumerate(cases):
        path = files["dir"] / f"bad{k}.npy"
        np.save(path, depth)
        capsys.readouterr()
        assert cli_run(["plan", "--depth", str(path), "--checkpoint", str(files["checkpoint"])]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("error:") == 1 and "no grasp" not in err, err


def test_a_depth_file_that_is_not_one_npy_array_is_named(files, capsys):
    d = files["dir"]
    np.savez(d / "arrays.npz", depth=np.zeros((240, 240), np.float32), mask=np.zeros((240, 240), bool))
    (d / "notes.npy").write_text("depth in metres\n")
    (d / "empty.npy").write_bytes(b"")
    cases = [(d / "arrays.npz", "an .npz archive (arrays: depth, mask); give one (H, W) array as a .npy file"),
             (files["scene"], "not a .npy file (its first bytes are b'{"),
             (d / "notes.npy", "not a .npy file (its first bytes are b'depth "),
             (d / "empty.npy", "not a .npy file (an empty file)")]
    for path, message in cases:
        capsys.readouterr()
        assert cli_run(["plan", "--depth", str(path), "--checkpoint", str(files["checkpoint"])]) == 2
        err = capsys.readouterr().err
        assert f"--depth {path}: {message}" in err and err.count("error:") == 1 and "pickled" not in err, err


def test_plan_refuses_inconsistent_options(files, capsys):
    cases = [
        (["--scene", str(files["scene"])], "--planner network needs --checkpoint"),
        (["--depth", "x.npy", "--planner", "oracle", "--gripper", GRIPPER], "needs --scene"),
        (["--scene", str(files["scene"]), "--depth", "x.npy", "--checkpoint", str(files["checkpoint"])], "give one input"),
        (["--scene", str(files["scene"]), "--checkpoint", str(files["jaw"]), "--gripper", GRIPPER], "is for gripper 'jaw'"),
        (["--scene", str(files["scene"]), "--planner", "bogus"], "--planner 'bogus'"),
        (["--depth", str(files["dir"] / "missing.npy"), "--checkpoint", str(files["checkpoint"])], "cannot read the depth image (No such file"),
        (["--scene", str(files["scene"]), "--planner", "oracle", "--gripper", GRIPPER, "--approach", "depth"], "with --planner network"),
        (["--scene", str(files["scene"]), "--checkpoint", str(files["checkpoint"]), "--approach", "sideways"], "--approach 'sideways'"),
        (["--scene", str(files["scene"]), "--checkpoint", str(files["jaw"]), "--approach", "depth"], "also predicts a yaw"),
    ]
    for argv, message in cases:
        capsys.readouterr()
        assert cli_run(["plan", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("error:") == 1, (argv, err)
