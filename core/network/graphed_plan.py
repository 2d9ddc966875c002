"""Depth image -> ranked grasps with the network and the decoding captured once in CUDA graphs and replayed
per image: `plan_network`'s result without its hundred-odd kernel launches and host round trips.

The planner owns static buffers of one image size on the network's device: the depth and the foreground
mask in, the maps the network predicts, the preferred (top-layer) pixels, the ranked candidates out
(`biggrasp.grasp_picking.ranked_rows`: K rows, the filler after the last peak flagged) and, for the
depth-normal approach, their approach axes. Where the decoding prefers the top layer, the preferred pixels
are `biggrasp.layers.top_layer_mask(view, scene)`, `plan_network`'s mask, found one of two ways:

- on the device, when the view has instance ids (all below `id_slots`) and no scene is given: its ids, its
  depth and its camera's numbers (`biggrasp.render.camera.device_camera_values`, one buffer that the approach
  reads too) go in with the depth and the mask, and a graph on a second CUDA stream computes the mask
  (`biggrasp.layers_torch.top_layer_mask_of_ids`, the host's bit for bit) while the network's graph runs (it
  reads the view, not the network's maps); nothing waits for the host between the network and the decoding:

      stream 1: copy depth -> network graph ---------------------------> decoding graph -> copy the K rows back
                                                                       ^          [-> approach graph -> copy the axes back]
      stream 2:   copy mask, ids, view depth, camera -> top-layer graph
      host:     prepares stream 2's inputs while the network runs; waits for the rows and poses them
                (`biggrasp.grasp_picking.poses_at`) [while the approach runs; waits for the axes]

- on the host otherwise (a scene's geometry; a bare depth image, segmented by depth on the host; ids the
  device's flags do not hold), computed while the GPU runs the network and copied in before the decoding:

      stream 1: copy depth -> network graph -> decoding graph -> copy the K rows back [-> approach as above]
      stream 2:   copy mask -> (host: top-layer mask) -> copy it ^

The choice costs a pass or two over the ids on the host (any id inside the mask, their maximum);
`top_layer_path` tells which way the last call took.

The approach: for heads whose approach may be the depth image's normal (a direction map, no yaw: the
chameleon's and the suction cup's, `ApproachConfig`), a graph after the decoding's computes
`biggrasp.render.depth_normals.depth_approach` at the K rows' pixels
(`biggrasp.render.depth_normals_torch.depth_approach_torch`, float32 axes equal to the host's or within 1e-6
rad of them). Its inputs are static buffers copied in each call where the call's `ApproachConfig` resolves
to ``depth`` (the view's camera, the config's radius and tilt limit: one graph serves every config), and its
window is `approach_half_px` pixels each side, fixed when the planner is built (from `camera`,
`approach_radius_m` and `nearest_depth_m`). Where a candidate's own window (`window_radii`) is wider, the
device flags it in the axes' buffer; that call then poses the grasps with the host's `depth_approach` after
the copy back, so that no result differs from `plan_network`'s silently. The rows come back before the approach
graph is done, so the host poses the candidates (points and frames) while the device computes their axes. `approach_path` tells which way the
last call took: ``device``, ``network`` (the predicted directions), or ``host (window beyond N px)``.

On a CPU the same steps run without graphs on the same buffers (what the tests check against the reference
decoding and the host's approach). A graph that cannot be captured raises NetworkError; nothing falls back
to the uncaptured path.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch

from biggrasp.errors import NetworkError
from biggrasp.grasp_picking import RankedGrasps, pixel_map_names, poses_at, ranked_rows, unpack_rows
from biggrasp.layers import top_layer_mask
from biggrasp.layers_torch import ids_fit, top_layer_mask_of_ids
from biggrasp.network.bignet import BigNet
from biggrasp.network.plan import STEP_MAP, TABLE_TOLERANCE_M, PlannedGrasp, approached_grasps, depth_approached_grasps
from biggrasp.render.camera import DEVICE_CAMERA_VALUES, Camera, CameraConfig, device_camera_values
from biggrasp.render.depth_normals import ApproachConfig
from biggrasp.render.depth_normals_torch import (APPROACH_VALUES, NEAREST_DEPTH_M, approach_values, depth_approach_torch, focal_px, inverse_z_row,
                                                 static_half_width)
from biggrasp.render.view import RenderedView

WARMUP_CALLS = 3  # before capture, on a side stream (cuDNN and the caching allocator settle)
ID_SLOTS = 1024  # covered flags of the device's top-layer mask: ids 0..1023 (a pile of the paper's s1-s4 has at most a few dozen)
DEVICE_MASK = "device"  # `GraphedPlanner.top_layer_path` of a call whose top-layer mask was computed on the device
DEVICE_APPROACH = "device"  # `GraphedPlanner.approach_path` of a call whose depth-normal axes were computed on the device


class GraphedPlanner:
    """`plan_network` for images of one size, its device work captured in CUDA graphs (see the module docstring).

    Parameters
    ----------
    network : a `BigNet` prepared for inference (`biggrasp.network.inference.for_inference`, any float dtype:
        bfloat16 on a GPU), on the device to plan on; used as it is (not copied: keep it unchanged).
    shape : (H, W) of the depth images, multiples of the network's stride.
    top : at most this many grasps (0: the decoding's ``max_grasps``), as `biggrasp.network.plan.decode`.
    id_slots : views whose instance ids are all below this get their top-layer mask on the device (its covered
        flags' buffer has this many entries); others, on the host.
    camera : the camera whose images it plans on (None: `CameraConfig`'s default focal length, the s1 camera's),
        for the depth-normal approach's static window: its half-width covers `approach_radius_m` at
        `nearest_depth_m` (`biggrasp.render.depth_normals_torch.static_half_width`); a call with a candidate
        nearer the camera, a larger radius or a longer focal length takes the host's approach instead.
    approach_radius_m : the largest `ApproachConfig.radius_m` the window covers (default: the config's default).
    nearest_depth_m : the nearest candidate depth the window covers, metres along the optical axis.
    branch_streams : the network graph runs each head branch on its own CUDA stream after the trunk
        (`BigNet.forward_raw`'s ``streams``; same kernels, same maps), so that their small batch-1 kernels overlap
        (on an H200 the bf16 network's graph took 0.743 instead of 1.133 ms). None (default): on CUDA, not on
        the CPU; True off CUDA is refused.
    """

    def __init__(self, network: BigNet, shape: tuple[int, int], *, top: int, id_slots: int = ID_SLOTS, camera: Camera | None = None,
                 approach_radius_m: float | None = None, nearest_depth_m: float = NEAREST_DEPTH_M, branch_streams: bool | None = None) -> None:
        if not isinstance(network, BigNet):
            raise NetworkError(f"GraphedPlanner captures a BigNet module (for_inference(...)), got {type(network).__name__}")
        h, w = (int(x) for x in shape)
        s = network.config.stride
        if h < s or w < s or h % s or w % s:
            raise NetworkError(f"images of {h} x {w} px; the network needs multiples of {s}")
        weight = next(network.parameters())
        self.network = network.eval()
        self.device, self.dtype, self.shape = weight.device, weight.dtype, (h, w)
        decoding = network.head.decoding
        self.decoding = decoding.with_updates(max_grasps=min(top, decoding.max_grasps) if top else decoding.max_grasps)
        channels = {name: o.channels for name, o in network.outputs.items()}
        self.channels = {name: channels[name] for name in pixel_map_names(self.decoding, channels, extra_maps=(STEP_MAP,))}
        self._depth = torch.zeros((h, w), dtype=torch.float32, device=self.device)
        self._mask = torch.zeros((h, w), dtype=torch.bool, device=self.device)
        self._preferred = torch.zeros((h, w), dtype=torch.bool, device=self.device) if self.decoding.prefer_top_layer else None
        if id_slots < 1:
            raise NetworkError(f"id_slots must be at least 1, got {id_slots}")
        self.id_slots = int(id_slots)
        # the device top-layer mask's inputs: the view's ids, its depth (the network's may be another) and camera
        self._ids = torch.zeros((h, w), dtype=torch.int32, device=self.device)
        self._view_depth = torch.zeros((h, w), dtype=torch.float32, device=self.device)
        self._camera = torch.zeros(DEVICE_CAMERA_VALUES, dtype=torch.float64, device=self.device)  # the view's camera (mask and approach)
        self.top_layer_path: str | None = None  # where the last call's top-layer mask came from (None: not preferred)
        # the depth-normal approach on the device, for heads it may resolve to (a direction map, no yaw)
        self.device_approach = self.decoding.approach == "map" and self.decoding.angle_maps is None
        radius = ApproachConfig().radius_m if approach_radius_m is None else float(approach_radius_m)
        self.approach_half_px = static_half_width(focal_px(camera) if camera is not None else CameraConfig().focal_px, radius, nearest_depth_m)
        self._z_row = torch.zeros(4, dtype=torch.float64, device=self.device)
        self._approach_values = torch.zeros(APPROACH_VALUES, dtype=torch.float64, device=self.device)
        self._camera[1] = self._camera[3] = self._camera[4] = 1.0  # warm-up and capture on finite numbers
        self._approach = torch.zeros(0)
        self._approach_on_device = False  # whether the last call ran the approach step
        self.approach_path: str | None = None  # how the last call's approach axes came: "network", DEVICE_APPROACH or "host (...)"
        self._maps: dict[str, torch.Tensor] = {}
        self._rows = torch.zeros(0)
        self._graphs: dict[str, torch.cuda.CUDAGraph] | None = None
        self._staging: dict[str, torch.Tensor] = {}
        if branch_streams is None:
            branch_streams = self.device.type == "cuda"
        if branch_streams and self.device.type != "cuda":
            raise NetworkError(f"branch_streams needs a network on CUDA, not on {self.device}")
        self._streams = [torch.cuda.Stream(self.device) for _ in network.branches] if branch_streams else None
        self._side = torch.cuda.Stream(self.device) if self.device.type == "cuda" else None  # the top-layer mask's, beside the network
        if self.device.type == "cuda":
            with torch.cuda.device(self.device):
                self._capture()
        elif self.device.type != "cpu":
            raise NetworkError(f"GraphedPlanner runs on CUDA (captured) or the CPU (uncaptured, for tests), not {self.device}")

    @property
    def captured(self) -> bool:
        """Whether the steps replay CUDA graphs (on CUDA) or run as plain calls (on the CPU)."""
        return self._graphs is not None

    @property
    def branch_streams(self) -> bool:
        """Whether the network's graph runs each head branch on its own CUDA stream."""
        return self._streams is not None

    def _network_step(self) -> None:
        with torch.no_grad():
            x = self._depth.to(self.dtype)[None, None].contiguous(memory_format=torch.channels_last)
            out = self.network(x, streams=self._streams)
            self._maps = {k: (v[0, 0] if v.shape[1] == 1 else v[0]).float() for k, v in out.items()}  # as network_outputs

    def _top_layer_step(self) -> None:
        self._preferred.copy_(top_layer_mask_of_ids(self._mask, self._ids, self._view_depth, self._camera, self.id_slots))

    def _decode_step(self) -> None:
        d, maps = self.decoding, self._maps
        holds = maps[d.holds_map] if d.holds_map is not None and d.holds_map in maps else None
        values = [maps[n] if maps[n].ndim == 3 else maps[n][None] for n in self.channels]
        with torch.no_grad():
            self._rows = ranked_rows(maps[d.quality_map], self._mask, d, preferred=self._preferred, holds=holds, values=values)

    def _approach_step(self) -> None:
        """The depth-normal axes at the ranked rows' pixels and the overflow flag, as (K, 4) float64 (the float32
        axes, then 1 where the candidate's window exceeds the static one)."""
        with torch.no_grad():
            axes, overflow = depth_approach_torch(self._depth, self._rows[:, 0], self._camera, self._z_row, self._approach_values,
                                                  self.approach_half_px, TABLE_TOLERANCE_M)
            self._approach = torch.cat([axes.to(torch.float64), overflow.to(torch.float64)[:, None]], dim=1)

    def _steps(self) -> dict[str, Any]:
        steps = {"network": self._network_step, "top layer": self._top_layer_step, "decoding": self._decode_step, "approach": self._approach_step}
        if self._preferred is None:
            del steps["top layer"]
        if not self.device_approach:
            del steps["approach"]
        return steps

    def _capture(self) -> None:
        """Warm-up on a side stream, then one graph per step; the buffers the steps write during capture (the
        maps, the rows) are the graphs' static outputs, read by the next step and copied back by `plan`."""
        steps = self._steps()
        stage = "warm-up"
        try:
            side = torch.cuda.Stream(self.device)
            side.wait_stream(torch.cuda.current_stream(self.device))
            with torch.cuda.stream(side):
                for _ in range(WARMUP_CALLS):
                    for step in steps.values():
                        step()
            torch.cuda.current_stream(self.device).wait_stream(side)
            torch.cuda.synchronize(self.device)
            graphs = {}
            for stage, step in steps.items():
                graphs[stage] = torch.cuda.CUDAGraph()
                with torch.cuda.graph(graphs[stage]):
                    step()
        except RuntimeError as err:
            raise NetworkError(f"capturing the planner's CUDA graphs on {self.device} failed ({stage}): {err}") from err
        self._graphs = graphs
        self._staging = {"depth": torch.empty(self.shape, dtype=torch.float32, pin_memory=True),
                         "mask": torch.empty(self.shape, dtype=torch.bool, pin_memory=True),
                         "preferred": torch.empty(self.shape, dtype=torch.bool, pin_memory=True),
                         "ids": torch.empty(self.shape, dtype=torch.int32, pin_memory=True),
                         "view depth": torch.empty(self.shape, dtype=torch.float32, pin_memory=True),
                         "camera": torch.empty(DEVICE_CAMERA_VALUES, dtype=torch.float64, pin_memory=True),
                         "rows": torch.empty(tuple(self._rows.shape), dtype=self._rows.dtype, pin_memory=True),
                         "z row": torch.empty(4, dtype=torch.float64, pin_memory=True),
                         "approach values": torch.empty(APPROACH_VALUES, dtype=torch.float64, pin_memory=True),
                         "approach": torch.empty(tuple(self._approach.shape), dtype=torch.float64, pin_memory=True)}

    def _load(self, name: str, target: torch.Tensor, array: np.ndarray) -> None:
        """`array` into the static input `target`: on CUDA through its pinned staging buffer, not waiting for the
        device (the previous call's sync is the last use of that buffer)."""
        if not self.captured:
            target.copy_(torch.from_numpy(np.ascontiguousarray(array)))
            return
        staging = self._staging[name]
        staging.numpy()[...] = array
        target.copy_(staging, non_blocking=True)

    def _image(self, name: str, a: Any, dtype) -> np.ndarray:
        a = np.asarray(a)
        if a.shape != self.shape:
            raise NetworkError(f"{name} has shape {a.shape}; this planner was captured for {self.shape[0]} x {self.shape[1]} images")
        return a.astype(dtype, copy=False)

    def plan(self, view: RenderedView, T_world_robot: np.ndarray, *, depth: np.ndarray | None = None, scene=None,
             approach=None) -> list[PlannedGrasp]:
        """`biggrasp.network.plan.plan_network(network, view, T_world_robot, top=top, depth=depth, scene=scene,
        approach=approach)`: grasps from the network's maps of `depth` ((H, W) float metres; default the view's)
        inside the view's foreground, the top-layer preference from `scene` when given, else from the view,
        approached as `approach` says (the depth-normal axes computed on the device, copied back with the rows;
        on the host where a candidate's window exceeds the static one). `top_layer_path` and `approach_path`
        tell afterwards where the top-layer mask and the approach axes were computed."""
        approach = ApproachConfig() if approach is None else approach
        along_depth = approach.resolve(self.decoding) == "depth"  # ConfigError for a head that cannot
        with torch.cuda.device(self.device) if self.captured else contextlib.nullcontext():  # the graphs replay on that device's current stream
            wait_rows, wait_axes = self._rows_of(view, depth, scene, approach if along_depth else None)
            rows = wait_rows()
            valid = rows[:, 1] > 0
            picked, scores, values = unpack_rows(rows, self.shape[1], self.channels)  # copies the peaks' rows out of the buffer
            vs, us = picked[:, 0], picked[:, 1]
            ranked = RankedGrasps.of(poses_at(view, self.decoding, vs, us, values), vs, us, scores, values, self.decoding)
            axes = wait_axes()  # the device computed them while the host posed the candidates
        if along_depth and not axes[valid, 3].any():
            self.approach_path = DEVICE_APPROACH
            return depth_approached_grasps(ranked, axes[valid, :3].astype(np.float32), view, self.decoding, T_world_robot)
        self.approach_path = f"host (window beyond {self.approach_half_px} px)" if along_depth else "network"
        return approached_grasps(ranked, view, view.depth if depth is None else depth, self.decoding, T_world_robot, approach)

    def _rows_of(self, view: RenderedView, depth: np.ndarray | None, scene, approach: ApproachConfig | None):
        """Enqueue one image's steps; returns a function that waits for the ranked rows and gives them as on the
        host ((K, ...) float64), and one that waits for the rest and gives, with `approach` (the depth normal's),
        the (K, 4) axes and overflow flags at them (None without it). On CUDA they are views of the staging
        buffers (read before the next call), and the rows come back before the approach step is done, so the
        host poses the candidates while the device computes their axes."""
        self._load("depth", self._depth, self._image("depth", view.depth if depth is None else depth, np.float32))
        depth_in = self._mark()
        self._step("network")  # it reads the depth alone: the host prepares the other inputs while the device runs it
        with self._beside_network(depth_in):  # the mask's and approach's inputs and the top-layer mask, on a second stream
            self._load("mask", self._mask, self._image("view.mask", view.mask, bool))
            self.top_layer_path = None if self._preferred is None else self._top_layer_path(view, scene)
            if approach is not None or self.top_layer_path == DEVICE_MASK:
                self._load("camera", self._camera, device_camera_values(view.camera))
            if approach is not None:
                self._load("z row", self._z_row, inverse_z_row(view.camera))
                self._load("approach values", self._approach_values, approach_values(approach.radius_m, approach.max_tilt_rad, view.camera))
            if self.top_layer_path == DEVICE_MASK:
                self._load("ids", self._ids, np.asarray(view.object_ids).astype(np.int32, copy=False))  # ids_fit: no wrap-around
                if depth is None:
                    self._view_depth.copy_(self._depth)
                else:
                    self._load("view depth", self._view_depth, self._image("view.depth", view.depth, np.float32))
                self._step("top layer")
            elif self._preferred is not None:
                self._load("preferred", self._preferred, self._image("top-layer mask", top_layer_mask(view, scene), bool))  # while the GPU runs the network
        self._step("decoding")
        self._approach_on_device = approach is not None
        if not self.captured:
            if approach is not None:
                self._step("approach")
            return (lambda: self._rows.numpy()), (lambda: None if approach is None else self._approach.numpy())
        rows = self._staging["rows"]
        rows.copy_(self._rows, non_blocking=True)
        rows_back = self._mark()
        axes = None
        if approach is not None:
            self._step("approach")
            axes = self._staging["approach"]
            axes.copy_(self._approach, non_blocking=True)
        stream = torch.cuda.current_stream(self.device)

        def wait_rows() -> np.ndarray:
            rows_back.synchronize()
            return rows.numpy()

        def wait_axes() -> np.ndarray | None:
            stream.synchronize()
            return None if axes is None else axes.numpy()

        return wait_rows, wait_axes

    def _mark(self) -> torch.cuda.Event | None:
        """On CUDA, an event recorded on the current stream at this point of its work (None on the CPU)."""
        if not self.captured:
            return None
        event = torch.cuda.Event()
        event.record()
        return event

    @contextlib.contextmanager
    def _beside_network(self, after: torch.cuda.Event | None):
        """On CUDA, work enqueued inside runs on the planner's second stream once the current stream has reached
        `after` (the depth's copy, before the network's graph), so beside the network, and the current stream
        waits for all of it afterwards (the decoding reads what it made); on the CPU, in line."""
        if not self.captured:
            yield
            return
        self._side.wait_event(after)
        with torch.cuda.stream(self._side):
            yield
        torch.cuda.current_stream(self.device).wait_stream(self._side)

    def _top_layer_path(self, view: RenderedView, scene) -> str:
        """`DEVICE_MASK` where the device's mask (`biggrasp.layers_torch.top_layer_mask_of_ids`) is the host's
        `top_layer_mask(view, scene)` bit for bit, else why the host computes it: a scene's geometry, a view
        without instance ids (the host segments its depth), ids the flags do not hold, a depth not float32."""
        if scene is not None:
            return "host (scene)"
        ids = self._image("view.object_ids", view.object_ids, np.asarray(view.object_ids).dtype)
        if not np.logical_and(view.mask, ids > 0).any():
            return "host (no instance ids)"
        if not ids_fit(ids, self.id_slots):
            return f"host (ids beyond id_slots={self.id_slots})"
        if np.asarray(view.depth).dtype != np.float32:
            return "host (view depth not float32)"
        return DEVICE_MASK

    def _step(self, name: str) -> None:
        if self._graphs is not None:
            self._graphs[name].replay()
        else:
            self._steps()[name]()

    def replay(self) -> None:
        """The steps of the last `plan` call again (the network, beside it the top-layer mask where it was the
        device's, then the decoding and the depth-normal approach where it ran) on its static inputs, without its
        copies, its host work or a wait for the device: the device's share of a call, for benchmarks to time."""
        with torch.cuda.device(self.device) if self.captured else contextlib.nullcontext():
            start = self._mark()
            self._step("network")
            with self._beside_network(start):
                if self.top_layer_path == DEVICE_MASK:
                    self._step("top layer")
            self._step("decoding")
            if self._approach_on_device:
                self._step("approach")

    def preferred(self) -> np.ndarray | None:
        """The top-layer pixels of the last `plan` call, copied to the host ((H, W) bool; None where the decoding
        prefers no layer)."""
        return None if self._preferred is None else self._preferred.cpu().numpy()

    def maps(self) -> dict[str, np.ndarray]:
        """The maps of the last `plan` call's depth, copied to the host ((H, W) or (C, H, W) float32)."""
        return {k: v.cpu().numpy() for k, v in self._maps.items()}
