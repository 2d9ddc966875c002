"""`biggrasp.render.depth_normals.depth_approach` in torch with static shapes: on a GPU it runs without a host
round trip and can be captured in a CUDA graph (`biggrasp.network.graphed_plan`).

For K candidate pixels (flat indices v W + u into the depth image, some of them filler that may hold anything),
a square window of a fixed half-width `half_px` is back-projected around each (float64, the host's
`RenderedView.points_world_at` formula); a window point takes part where it lies in the image, within the
pixel's own half-width (`biggrasp.render.smoothing.window_radii`: ceil(radius f / z)), is foreground (more than
`min_height_m` above the table) and lies within `radius_m` of the pixel's point, as on the host. The centroid
and the 3x3 covariance of the kept points are float64 sums; the normal is the eigenvector of the covariance's
smallest eigenvalue in closed form (`smallest_eigenvectors`: no `torch.linalg.eigh`, which may wait for the
device), turned towards the camera, then tilted at most `max_tilt_rad` from vertical as `approach_axes` does.
A pixel without a point, or with fewer than `MIN_POINTS` kept points, gets +z, as on the host.

Where a candidate's own half-width exceeds `half_px`, the window is too small to give the host's result:
`overflow` flags those rows (the caller copies it back and takes the host's path). `static_half_width` sizes the
window from the camera, the largest radius and the nearest depth a candidate may have (`NEAREST_DEPTH_M`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from biggrasp.render.camera import DEVICE_CAMERA_VALUES, Camera
from biggrasp.render.depth_normals import MIN_POINTS

NEAREST_DEPTH_M = 0.35  # a candidate nearer the camera than this may overflow the static window (the s1 camera: 0.77 m above the table)
APPROACH_VALUES = 6  # radius, radius², radius f, tilt limit, sin and cos of it: see approach_values
MAX_HALF_PX = 4096  # window_radii's cap


def inverse_z_row(camera: Camera) -> np.ndarray:
    """(4,) float64: the camera-z row of inv(T_world_camera), as `window_radii` computes a point's depth."""
    T = np.linalg.inv(np.asarray(camera.T_world_camera, np.float64))
    return np.array([T[:3, :3].T[0, 2], T[:3, :3].T[1, 2], T[:3, :3].T[2, 2], T[2, 3]], np.float64)


def approach_values(radius_m: float, max_tilt_rad: float, camera: Camera) -> np.ndarray:
    """(6,) float64: radius, radius², radius times the larger focal length, the tilt limit and its sine and
    cosine, each computed as the host computes it (Python floats), so that the device compares the same numbers."""
    limit = float(max_tilt_rad)
    return np.array([radius_m, radius_m * radius_m, radius_m * focal_px(camera), limit, math.sin(limit), math.cos(limit)], np.float64)


def static_half_width(focal: float, radius_m: float, nearest_depth_m: float = NEAREST_DEPTH_M) -> int:
    """The window half-width (px) that covers `radius_m` for every candidate at least `nearest_depth_m` from the
    camera along its axis: ceil(radius f / nearest), `focal` the camera's larger focal length in px (`focal_px`,
    as `window_radii` takes it)."""
    if not nearest_depth_m > 0 or not radius_m >= 0 or not focal > 0:
        raise ValueError(f"focal and nearest_depth_m must be > 0 and radius_m >= 0, got {focal}, {nearest_depth_m}, {radius_m}")
    return int(min(math.ceil(radius_m * focal / nearest_depth_m), MAX_HALF_PX))


def focal_px(camera: Camera) -> float:
    """The larger of the camera's focal lengths, px (the one `window_radii` sizes windows with)."""
    return max(float(camera.K[0, 0]), float(camera.K[1, 1]))


def _rows_cross(m: torch.Tensor) -> torch.Tensor:
    """(K, 3) unit vectors along the longest cross product of two rows of (K, 3, 3) `m` (the null vector of a
    rank-2 matrix; zero where every cross product is zero)."""
    crosses = torch.linalg.cross(m, m.roll(-1, dims=1), dim=-1)  # r0 x r1, r1 x r2, r2 x r0
    lengths = torch.linalg.vector_norm(crosses, dim=-1)
    best = lengths.argmax(dim=1, keepdim=True)
    vector = torch.take_along_dim(crosses, best[..., None], dim=1)[:, 0]
    length = torch.take_along_dim(lengths, best, dim=1)
    return vector / torch.where(length > 0, length, math.inf)  # 0 / inf: zero


def smallest_eigenvectors(a: torch.Tensor) -> torch.Tensor:
    """(K, 3) float64 unit eigenvectors of the smallest eigenvalues of symmetric (K, 3, 3) float64 matrices, in
    closed form with static shapes (no sync): D. Eberly's robust 3x3 eigensolver.

    Each matrix is scaled by its largest entry; its eigenvalues are the trigonometric ones (q + 2 p cos(φ + 2πj/3),
    φ = acos(det((A - qI) / p) / 2) / 3, q the mean of the diagonal). The eigenvalue farther from the middle one
    is the accurate one: where that is the smallest (det < 0), the eigenvector is the longest cross product of two
    rows of A - λI; else the largest's eigenvector v1 is found so, and the smallest's is the 2 x 2 symmetric
    problem's (an atan2 rotation) in the plane orthogonal to v1, so that it stays accurate when the two smaller
    eigenvalues are close (an elongated patch). Degenerate cases, where the eigenvector is not unique (LAPACK's
    choice is then as arbitrary): a double smallest eigenvalue (collinear points) gives a vector orthogonal to
    v1; a multiple of the identity (or zero), +z."""
    scale = a.abs().amax(dim=(1, 2), keepdim=True)
    b = a / torch.where(scale > 0, scale, 1.0)
    eye = torch.eye(3, dtype=a.dtype, device=a.device)
    q = b.diagonal(dim1=1, dim2=2).mean(dim=1)[:, None, None]
    centred = b - q * eye
    p = torch.sqrt((centred * centred).sum(dim=(1, 2), keepdim=True) / 6.0)
    c = centred / torch.where(p > 0, p, 1.0)
    half_det = (c[:, 0] * torch.linalg.cross(c[:, 1], c[:, 2], dim=-1)).sum(dim=-1) / 2.0
    phi = torch.acos(half_det.clamp(-1.0, 1.0)) / 3.0
    smallest_first = half_det < 0
    # the eigenvalue with the larger gap: the smallest (det < 0) or the largest, and its eigenvector
    first = q + 2.0 * p * torch.cos(torch.where(smallest_first, phi + 2.0 * math.pi / 3.0, phi))[:, None, None]
    v = _rows_cross(b - first * eye)
    # the 2 x 2 problem orthogonal to the largest's v: the basis u = v x (e_y or e_x, the axis v leans from less), w = v x u
    u = torch.linalg.cross(v, torch.where((v[:, 0].abs() > v[:, 1].abs())[:, None], eye[1], eye[0]), dim=-1)
    u = u / torch.where(u.norm(dim=1, keepdim=True) > 0, u.norm(dim=1, keepdim=True), 1.0)
    w = torch.linalg.cross(v, u, dim=-1)
    uw = torch.stack([u, w], dim=2)  # (K, 3, 2)
    m = uw.transpose(1, 2) @ b @ uw  # (K, 2, 2)
    theta = 0.5 * torch.atan2(2.0 * m[:, 0, 1], m[:, 0, 0] - m[:, 1, 1])  # (cos θ, sin θ): the larger of the two; the smaller is orthogonal
    deflated = -torch.sin(theta)[:, None] * u + torch.cos(theta)[:, None] * w
    out = torch.where(smallest_first[:, None], v, deflated)
    usable = (p[:, 0, 0] > 0) & (torch.linalg.vector_norm(out, dim=1) > 0.5)
    return torch.where(usable[:, None], out, eye[2])


def approach_axes_torch(normals: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """`biggrasp.render.smoothing.approach_axes` of (K, 3) float64 normals (zero: none) in torch, the same
    float64 operations, as (K, 3) float32; `values`: `approach_values` (the tilt limit, its sine and cosine)."""
    limit, sin_limit, cos_limit = values[3], values[4], values[5]
    length = torch.linalg.vector_norm(normals, dim=1)
    vertical = torch.zeros_like(normals)
    vertical[:, 2] = 1.0
    a = torch.where((length > 1e-12)[:, None], normals / torch.clamp(length, min=1e-300)[:, None], vertical)
    horizontal = torch.linalg.vector_norm(a[:, :2], dim=1)
    tilt = torch.atan2(horizontal, a[:, 2])
    heading = a[:, :2] / torch.clamp(horizontal, min=1e-300)[:, None]
    east = torch.zeros_like(heading)
    east[:, 0] = 1.0  # no tensor from a Python list: that copy from the host could not be captured
    heading = torch.where((horizontal <= 1e-12)[:, None], east, heading)
    limited = torch.cat([heading * sin_limit, cos_limit.expand(len(a))[:, None]], dim=1)
    a = torch.where((tilt > limit)[:, None], limited, a)
    a = a / torch.linalg.vector_norm(a, dim=1)[:, None]
    return a.to(torch.float32)


def _world_points(u: torch.Tensor, v: torch.Tensor, depth: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
    """(..., 3) float64 world points of pixels (u, v) (float64) with depths `depth` (float32), NaN where depth
    <= 0: `RenderedView._points`' formula."""
    cx, fx, cy, fy = camera[0], camera[1], camera[2], camera[3]
    R, t = camera[5:14].reshape(3, 3), camera[14:17]
    z = depth.to(torch.float64)
    p_cam = torch.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], dim=-1)
    p = p_cam @ R.T + t
    return torch.where((depth <= 0)[..., None], torch.full_like(p, float("nan")), p)


def depth_approach_torch(depth: torch.Tensor, flat: torch.Tensor, camera: torch.Tensor, z_row: torch.Tensor, values: torch.Tensor,
                         half_px: int, min_height_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """`depth_approach(depth, camera, pixels, radius_m, max_tilt_rad, min_height_m=min_height_m)` at K pixels,
    on `depth`'s device with static shapes and no host sync (see the module docstring).

    Parameters
    ----------
    depth : (H, W) float32 metres along the optical axis (0: no return).
    flat : (K,) float64 or integer flat pixel indices v W + u (values outside the image, NaN, are clamped:
        filler rows may hold anything; their results are meaningless).
    camera : (17,) float64 `biggrasp.render.camera.device_camera_values`; z_row : (4,) float64 `inverse_z_row`.
    values : (6,) float64 `approach_values` (radius, tilt limit).
    half_px : the static window's half-width (`static_half_width`).
    min_height_m : the foreground is what stands more than this above the table (world z = 0).

    Returns
    -------
    ((K, 3) float32 unit approach axes, (K,) bool overflow: the pixel's own window (`window_radii`) is wider
    than `half_px`, so its axis may differ from the host's).
    """
    if depth.ndim != 2 or camera.shape != (DEVICE_CAMERA_VALUES,) or values.shape != (APPROACH_VALUES,) or z_row.shape != (4,):
        raise ValueError(f"depth_approach_torch takes an (H, W) depth, ({DEVICE_CAMERA_VALUES},) camera, (4,) z row and "
                         f"({APPROACH_VALUES},) values, got {tuple(depth.shape)}, {tuple(camera.shape)}, {tuple(z_row.shape)}, {tuple(values.shape)}")
    if half_px < 0:
        raise ValueError(f"half_px must be >= 0, got {half_px}")
    h, w = depth.shape
    dev = depth.device
    index = torch.nan_to_num(flat.to(torch.float64), nan=0.0).clamp(0, h * w - 1).to(torch.int64)
    pv, pu = index // w, index % w
    offsets = torch.arange(-half_px, half_px + 1, device=dev)
    side = 2 * half_px + 1
    dv, du = offsets[:, None].expand(side, side).reshape(-1), offsets[None, :].expand(side, side).reshape(-1)  # (S,) row-major: the centre is S // 2
    ring = torch.maximum(dv.abs(), du.abs()).to(torch.float64)  # the smallest half-width whose window holds the offset
    wv, wu = pv[:, None] + dv, pu[:, None] + du  # (K, S)
    inside = (wv >= 0) & (wv < h) & (wu >= 0) & (wu < w)
    points = _world_points(wu.to(torch.float64), wv.to(torch.float64), depth.reshape(-1)[wv.clamp(0, h - 1) * w + wu.clamp(0, w - 1)], camera)
    centre = points[:, side * side // 2]  # (K, 3): the pixel's own point
    finite = torch.isfinite(centre).all(dim=-1)
    # the pixel's own half-width, as window_radii computes it from the (NaN -> 0) point
    z = (torch.nan_to_num(centre, nan=0.0) * z_row[:3]).sum(dim=-1) + z_row[3]
    radius2, radius_f = values[1], values[2]
    own = torch.clamp(torch.ceil(radius_f / torch.clamp(z, min=1e-6)), max=float(MAX_HALF_PX))
    overflow = finite & (own > half_px)
    inside &= ring <= own[:, None]
    foreground = torch.nan_to_num(points[..., 2], nan=-math.inf) > min_height_m
    d = points - centre[:, None]
    kept = inside & foreground & ((d * d).sum(dim=-1) <= radius2)  # NaN compares False
    zero = torch.zeros((), dtype=torch.float64, device=dev)
    kept_points = torch.where(kept[..., None], points, zero)
    count = kept.sum(dim=1)
    centroid = kept_points.sum(dim=1) / torch.clamp(count, min=1).to(torch.float64)[:, None]
    centred = torch.where(kept[..., None], points - centroid[:, None], zero)
    covariance = torch.einsum("ksi,ksj->kij", centred, centred)
    normal = smallest_eigenvectors(covariance)
    viewpoint = camera[14:17]
    normal = torch.where((((viewpoint - centre) * normal).sum(dim=-1) >= 0)[:, None], normal, -normal)
    normal = torch.where((finite & (count >= MIN_POINTS))[:, None], normal, zero)
    return approach_axes_torch(normal, values), overflow
