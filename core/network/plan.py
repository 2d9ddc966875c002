"""Depth image -> ranked grasps, each the 8-parameter grasp of eq. (1) in the image, camera, world and robot
frames (eq. 2), through one interface for every planner.

Planners: ``network`` (a checkpoint's predicted maps, decoded as the gripper's head declares:
`biggrasp.grasp_picking.pick_grasps`, i.e. the smoothed quality's peaks, posed along the predicted
direction; for the chameleon on top-layer objects first and never where the predicted ``holds`` is below
0.5; a checkpoint whose head predicts no ``holds`` is decoded on its quality alone), ``oracle`` (the same
decoding of the simulator's own labels, with their ``holds`` map), and the paper's baselines
``random`` (a foreground pixel) and ``centroid`` (the top object's best pixel near its mass centre), which
take the labels' pose at their pixel. The label planners need the scene (the simulator labels it).

A grasp: pixel (u, v) and its depth, the approach direction d (unit, pointing out of the surface; the
gripper moves along -d), the quality q, the gripping step s (metres; the head's ``step`` map where it
predicts one, else 0) and, where the maps carry the decoding's ``holds_map``, its value there (the labels'
0/1 flag, or the network's probability that the grasp holds; None otherwise). Frames: camera (OpenCV optical), world (table plane z = 0), robot (the arm's base,
`biggrasp.robots.iiwa14.RobotPlacement`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from biggrasp.errors import NetworkError
from biggrasp.render.camera import Camera
from biggrasp.render.view import RenderedView

PLANNERS = ("network", "oracle", "random", "centroid")
LABEL_PLANNERS = ("oracle", "random", "centroid")
TABLE_TOLERANCE_M = 0.002  # pixels less than this above the table plane are table, not objects (the 2 mm noise)
STEP_MAP = "step"


@dataclass(frozen=True)
class PlannedGrasp:
    """One ranked grasp (rank 0 best). Points in metres, directions unit vectors."""

    rank: int
    pixel: tuple[int, int]
    depth_m: float
    quality: float
    score: float
    step_m: float
    point_world: np.ndarray
    direction_world: np.ndarray
    point_camera: np.ndarray
    direction_camera: np.ndarray
    point_robot: np.ndarray
    direction_robot: np.ndarray
    holds: float | None = None
    network_direction_world: np.ndarray | None = None  # the network's predicted axis, where d is another (the depth image's)
    # where the decoding has a yaw (a parallel jaw): the grasp frame's x, the axis the fingers close along
    # (either way: the jaw is symmetric), unit, perpendicular to d; and the opening width where it has a width map
    closing_axis_world: np.ndarray | None = None
    closing_axis_camera: np.ndarray | None = None
    closing_axis_robot: np.ndarray | None = None
    width_m: float | None = None

    def to_json(self) -> dict[str, Any]:
        r = lambda a: [round(float(x), 6) for x in a]  # noqa: E731
        world = {"p": r(self.point_world), "d": r(self.direction_world)}
        if self.network_direction_world is not None:
            world["d_network"] = r(self.network_direction_world)
        camera = {"p": r(self.point_camera), "d": r(self.direction_camera)}
        robot = {"p": r(self.point_robot), "d": r(self.direction_robot)}
        if self.closing_axis_world is not None:
            world["x"], camera["x"], robot["x"] = r(self.closing_axis_world), r(self.closing_axis_camera), r(self.closing_axis_robot)
        return {
            "rank": self.rank, "q": self.quality, "score": self.score, "s_m": self.step_m, "holds": self.holds,
            **({} if self.width_m is None else {"width_m": self.width_m}),
            "image": {"u": self.pixel[0], "v": self.pixel[1], "depth_m": self.depth_m, "d": r(self.direction_camera)},
            "camera": camera,
            "world": world,
            "robot": robot,
        }


NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = b"PK\x03\x04"  # an .npz archive is a zip file


def read_depth_file(path: str | Path, option: str = "--depth") -> np.ndarray:
    """The array of a .npy file (`numpy.save`), for `depth_view`; NetworkError naming `option` and the file
    when it is missing, an .npz archive (naming its arrays), not a .npy file at all, or cut short."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(NPY_MAGIC))
    except OSError as err:
        raise NetworkError(f"{option} {path}: cannot read the depth image ({err.strerror or type(err).__name__})") from None
    if head.startswith(ZIP_MAGIC):
        try:
            with np.load(path, allow_pickle=False) as archive:
                names = ", ".join(archive.files) or "none"
        except (OSError, ValueError):
            names = "unreadable"
        raise NetworkError(f"{option} {path}: an .npz archive (arrays: {names}); give one (H, W) array as a .npy file (numpy.save)")
    if head != NPY_MAGIC:
        what = "an empty file" if not head else f"its first bytes are {head!r}"
        raise NetworkError(f"{option} {path}: not a .npy file ({what}); give one (H, W) array saved with numpy.save")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise NetworkError(f"{option} {path}: not a readable .npy array ({err})") from None


def depth_view(depth: Any, camera: Camera, *, table_tolerance_m: float = TABLE_TOLERANCE_M) -> RenderedView:
    """A view of a depth image alone: (H, W) float metres along the optical axis, 0 where no return. The
    foreground is what stands more than `table_tolerance_m` above the table plane. NetworkError for a
    depth of another shape or dtype than expected, with NaN, infinite or negative values, without any
    return, or with most returns beyond twice the table's distance (millimetres or centimetres, not metres)."""
    if not isinstance(depth, np.ndarray):
        raise NetworkError(f"depth must be a NumPy array, got {type(depth).__name__}")
    if depth.dtype not in (np.float32, np.float64):
        raise NetworkError(f"depth must be float32 or float64 metres, got {depth.dtype}")
    if depth.shape != (camera.height, camera.width):
        raise NetworkError(f"depth has shape {depth.shape}; the camera takes {camera.height} x {camera.width} images")
    bad = ~np.isfinite(depth)
    if bad.any():
        raise NetworkError(f"depth has {int(bad.sum())} NaN or infinite pixels (use 0 for pixels without a return)")
    if (depth < 0).any():
        raise NetworkError(f"depth has {int((depth < 0).sum())} negative pixels")
    returns = depth > 0
    if not returns.any():
        raise NetworkError(f"depth has no return: all {depth.size} pixels are 0 (no return), so it shows neither table nor objects")
    depth = depth.astype(np.float32)
    view = RenderedView(depth=depth, mask=np.zeros(depth.shape, bool), object_ids=np.zeros(depth.shape, np.int32),
                        normals=np.zeros((*depth.shape, 3), np.float32), camera=camera)
    height = view.points_world()[..., 2]
    camera_height = float(camera.T_world_camera[2, 3])
    below = returns & (height < -camera_height)  # farther than twice the table: behind an opaque table
    if below.sum() > returns.sum() / 2:
        raise NetworkError(f"depth: {int(below.sum())} of {int(returns.sum())} returns lie beyond twice the table's distance, behind the table "
                           f"(median depth {float(np.median(depth[returns])):.4g}; the camera is {camera_height:.3g} m above the table): "
                           "depth must be in metres (a depth in millimetres divided by 1000)")
    mask = (depth > 0) & np.nan_to_num(height > table_tolerance_m, nan=False)
    return RenderedView(depth=depth, mask=mask, object_ids=view.object_ids, normals=view.normals, camera=camera)


def _frames(view: RenderedView, T_world_robot: np.ndarray, points: np.ndarray, directions: np.ndarray):
    T_camera_world = np.linalg.inv(view.camera.T_world_camera)
    T_robot_world = np.linalg.inv(T_world_robot)

    def move(T, p, d):
        return p @ T[:3, :3].T + T[:3, 3], d @ T[:3, :3].T

    return move(T_camera_world, points, directions), move(T_robot_world, points, directions)


def _planned(view: RenderedView, T_world_robot: np.ndarray, pixels: np.ndarray, points: np.ndarray, directions: np.ndarray,
             quality: np.ndarray, score: np.ndarray, step: np.ndarray, holds: np.ndarray | None = None,
             network_directions: np.ndarray | None = None, closing: np.ndarray | None = None,
             width: np.ndarray | None = None) -> list[PlannedGrasp]:
    (pc, dc), (pr, dr) = _frames(view, T_world_robot, points, directions)
    xc = xr = None
    if closing is not None:
        closing = np.asarray(closing, dtype=np.float64)
        (_, xc), (_, xr) = _frames(view, T_world_robot, points, closing)
    return [
        PlannedGrasp(rank=k, pixel=(int(pixels[k, 0]), int(pixels[k, 1])), depth_m=float(view.depth[pixels[k, 1], pixels[k, 0]]),
                     quality=float(quality[k]), score=float(score[k]), step_m=float(step[k]), point_world=points[k], direction_world=directions[k],
                     point_camera=pc[k], direction_camera=dc[k], point_robot=pr[k], direction_robot=dr[k],
                     holds=None if holds is None else float(holds[k]),
                     network_direction_world=None if network_directions is None else network_directions[k],
                     closing_axis_world=None if closing is None else closing[k], closing_axis_camera=None if xc is None else xc[k],
                     closing_axis_robot=None if xr is None else xr[k], width_m=None if width is None else float(width[k]))
        for k in range(len(pixels))
    ]


def _closing(decoding, poses) -> np.ndarray | None:
    """The poses' closing axes (frame x, (G, 3)) where `decoding` has a yaw (angle maps), else None: the
    rotation of an axisymmetric pad or cup about its approach is no part of its grasp."""
    return poses.closing_axis if decoding is not None and decoding.angle_maps is not None else None


def _holds_at(maps, decoding, vs: np.ndarray, us: np.ndarray) -> np.ndarray | None:
    """The decoding's ``holds_map`` at the pixels (a label's 0/1, a network's probability); None where the
    maps carry none."""
    name = decoding.holds_map if decoding is not None else None
    if name is None or name not in maps:
        return None
    return np.asarray(maps[name], dtype=np.float64)[vs, us]


def planned_grasps(ranked, view: RenderedView, decoding, T_world_robot: np.ndarray,
                   network_directions: np.ndarray | None = None) -> list[PlannedGrasp]:
    """`PlannedGrasp`s of a decoding's `RankedGrasps` (`biggrasp.grasp_picking.pick_grasps` with the
    ``step`` map among its extra maps): the step there (0 where the maps have none), the holds map there and,
    where given, the network's own approach axes ((N, 3) world, `PlannedGrasp.network_direction_world`)."""
    if len(ranked.pixels) == 0:
        return []
    values = ranked.values
    step = values[STEP_MAP] if STEP_MAP in values else np.zeros(len(ranked.pixels))
    holds = values.get(decoding.holds_map) if decoding.holds_map is not None else None
    return _planned(view, T_world_robot, ranked.pixels, ranked.poses.position, ranked.poses.approach, ranked.quality, ranked.scores, step, holds,
                    network_directions, _closing(decoding, ranked.poses), ranked.width_m)


def decode(maps: dict[str, Any], mask: np.ndarray, view: RenderedView, decoding, T_world_robot: np.ndarray, top: int,
           scene=None) -> list[PlannedGrasp]:
    """The head's decoding (`pick_grasps`) of `maps` ((H, W) or (C, H, W) arrays, or tensors on one device:
    decoded there) into at most `top` grasps. A decoding that prefers top-layer objects finds them in
    `scene` when given (the pile the view shows), else in the view itself (`biggrasp.layers.top_layer_mask`,
    on the host: with maps on a GPU it runs while the GPU still computes them)."""
    return planned_grasps(ranked_grasps(maps, mask, view, decoding, top, scene), view, decoding, T_world_robot)


def ranked_grasps(maps: dict[str, Any], mask: np.ndarray, view: RenderedView, decoding, top: int, scene=None):
    """`decode`'s `RankedGrasps` (with the ``step`` map's values), before they become `PlannedGrasp`s."""
    from biggrasp.grasp_picking import pick_grasps

    decoding = decoding.with_updates(max_grasps=min(top, decoding.max_grasps) if top else decoding.max_grasps)
    preferred = None
    if decoding.prefer_top_layer:
        from biggrasp.layers import top_layer_mask

        preferred = top_layer_mask(view, scene)
    return pick_grasps(maps, mask, view, decoding, preferred, extra_maps=(STEP_MAP,))


def with_approach(ranked, depth: np.ndarray, camera: Camera, decoding, approach) -> Any:
    """`ranked` (`RankedGrasps`) with its approach axes from `approach` (`ApproachConfig`, resolved for
    `decoding`): unchanged for ``network``; for ``depth``, each grasp re-posed at its point along the surface
    normal of `depth` ((H, W) metres along the optical axis, the image the network saw) at its pixel,
    smoothed over `approach.radius_m` (`biggrasp.render.depth_normals.depth_approach`; the foreground is
    what stands more than `TABLE_TOLERANCE_M` above the table, as for `depth_view`)."""
    if approach.resolve(decoding) == "network" or len(ranked.pixels) == 0:
        return ranked
    return reposed(ranked, depth_axes(ranked, depth, camera, approach))


def depth_axes(ranked, depth: np.ndarray, camera: Camera, approach) -> np.ndarray:
    """(N, 3) float32 depth-normal approach axes at `ranked`'s pixels (`depth_approach` with `approach`'s radius
    and tilt limit; the foreground is what stands more than `TABLE_TOLERANCE_M` above the table)."""
    from biggrasp.render.depth_normals import depth_approach

    return depth_approach(depth, camera, ranked.pixels, approach.radius_m, approach.max_tilt_rad, min_height_m=TABLE_TOLERANCE_M)


def reposed(ranked, axes: np.ndarray) -> Any:
    """`ranked` (`RankedGrasps`) re-posed at its points along `axes` ((N, 3) unit approach axes, one a grasp)."""
    import dataclasses

    from biggrasp.grasps import GraspPoses

    return dataclasses.replace(ranked, poses=GraspPoses.from_approach(ranked.poses.position, axes))


def depth_approached_grasps(ranked, axes: np.ndarray, view: RenderedView, decoding, T_world_robot: np.ndarray) -> list[PlannedGrasp]:
    """`approached_grasps`' grasps for the depth-normal approach, its axes given ((N, 3) float32, `depth_approach`'s
    at the grasps' pixels, e.g. computed on a GPU): posed along them, each also carrying the network's direction
    (`PlannedGrasp.network_direction_world`)."""
    if len(ranked.pixels) == 0:
        return []
    return planned_grasps(reposed(ranked, axes), view, decoding, T_world_robot, np.asarray(ranked.poses.approach, dtype=np.float64))


def network_outputs(model, depth: np.ndarray) -> dict[str, Any]:
    """The model's maps of one (H, W) depth image, as (H, W) / (C, H, W) float32 tensors on the model's device
    (the model may sit on any device, in any float dtype); nothing waits for them to be computed."""
    import torch

    from biggrasp.grasp_picking import device_tensor

    weight = next(model.parameters())
    x = device_tensor(np.ascontiguousarray(depth, dtype=np.float32), weight.device, weight.dtype)[None, None]
    with torch.no_grad():
        out = model(x.contiguous(memory_format=torch.channels_last))
    return {k: (v[0, 0] if v.shape[1] == 1 else v[0]).float() for k, v in out.items()}


def network_maps(model, depth: np.ndarray) -> dict[str, np.ndarray]:
    """`network_outputs` as NumPy arrays on the host."""
    return {k: v.cpu().numpy() for k, v in network_outputs(model, depth).items()}


def plan_network(model, view: RenderedView, T_world_robot: np.ndarray, *, top: int, depth: np.ndarray | None = None, scene=None,
                 approach=None) -> list[PlannedGrasp]:
    """Grasps from the network's maps of `depth` (default the view's), decoded on the model's device inside
    the view's foreground (`scene`: the pile the view shows, when known, for the top-layer preference),
    approached as `approach` (`ApproachConfig`; None: its defaults) says (`approached_grasps`)."""
    image = view.depth if depth is None else depth
    decoding = model.head.decoding
    ranked = ranked_grasps(network_outputs(model, image), view.mask, view, decoding, top, scene)
    return approached_grasps(ranked, view, image, decoding, T_world_robot, approach)


def approached_grasps(ranked, view: RenderedView, depth: np.ndarray, decoding, T_world_robot: np.ndarray, approach=None) -> list[PlannedGrasp]:
    """`ranked` (`RankedGrasps` decoded from a network's maps of `depth`) as planned grasps, approached as
    `approach` (`ApproachConfig`; None: its defaults) says: along the predicted direction, or along the surface
    normal of `depth` (`with_approach`; each grasp then also carries the network's direction,
    `PlannedGrasp.network_direction_world`)."""
    from biggrasp.render.depth_normals import ApproachConfig

    approach = ApproachConfig() if approach is None else approach
    if approach.resolve(decoding) == "network" or len(ranked.pixels) == 0:
        return planned_grasps(ranked, view, decoding, T_world_robot)
    return depth_approached_grasps(ranked, depth_axes(ranked, depth, view.camera, approach), view, decoding, T_world_robot)


def plan_labels(planner: str, labels, view: RenderedView, scene, decoding, T_world_robot: np.ndarray, *, top: int, seed: int) -> list[PlannedGrasp]:
    """``oracle``: the head's decoding of the simulator's labels; ``random`` / ``centroid``: one grasp at the
    baseline's pixel, with the labels' pose there."""
    if planner == "oracle":
        return decode(dict(labels.maps), labels.mask, view, decoding, T_world_robot, top, scene)
    from biggrasp.sim.planners import centroid_candidates

    v, u = np.nonzero(labels.mask)
    if len(v) == 0:
        return []
    if planner == "random":
        k = int(np.random.default_rng(seed).integers(len(v)))
        v, u = v[k], u[k]
    else:
        candidates = centroid_candidates(view, scene)
        if candidates is None:
            return []
        cv, cu = candidates
        labelled = labels.mask[cv, cu]
        if not labelled.any():
            return []
        cv, cu = cv[labelled], cu[labelled]
        k = int(np.argmax(labels.maps["quality"][cv, cu]))
        v, u = cv[k], cu[k]
    index = int(np.count_nonzero(labels.mask.reshape(-1)[: int(v) * labels.mask.shape[1] + int(u)]))  # row-major order of the labelled pixels
    poses = labels.results.poses
    q = float(labels.maps["quality"][v, u]) if "quality" in labels.maps else float("nan")
    step = float(labels.maps[STEP_MAP][v, u]) if STEP_MAP in labels.maps else 0.0
    closing = _closing(decoding, poses)
    width = None if decoding.width_map is None or decoding.width_map not in labels.maps else np.array([labels.maps[decoding.width_map][v, u]])
    return _planned(view, T_world_robot, np.array([[int(u), int(v)]]), poses.position[index][None], poses.approach[index][None],
                    np.array([q]), np.array([q]), np.array([step]), _holds_at(labels.maps, decoding, np.array([v]), np.array([u])),
                    closing=None if closing is None else closing[index][None], width=width)


def arm_motions(grasps: list[PlannedGrasp], definition, spec, view: RenderedView, scene=None, parts_of=None) -> list[dict[str, Any]]:
    """Whether the arm, with the gripper's tool (its executor's), can make each grasp from its home posture
    (`biggrasp.sim.reach.ArmReach`): the TCP `step_m` past the grasp point along -d, a jaw's fingers closing
    along its `closing_axis_world`; with `scene` (the pile the view shows, `parts_of` its objects' convex
    pieces) also collision-checked, the object seen at the grasp's pixel being the one gripped. Per grasp
    ``{"reachable", "reason", "stage", "detail"}`` (the last three None where it is reachable)."""
    from biggrasp.robots.motion import MotionFailure
    from biggrasp.sim.benchmark import make_executor
    from biggrasp.sim.reach import ArmReach

    if not grasps:
        return []
    reach = ArmReach(make_executor(definition, spec).tool, scene=scene, parts_of=parts_of)
    out = []
    for g in grasps:
        target = int(view.object_ids[g.pixel[1], g.pixel[0]]) if scene is not None else 0
        plan = reach.check(g.point_world, g.direction_world, g.step_m, target, g.closing_axis_world)
        failed = isinstance(plan, MotionFailure)
        out.append({"reachable": not failed, "reason": plan.reason if failed else None, "stage": plan.stage if failed else None,
                    "detail": plan.detail if failed else None})
    return out
