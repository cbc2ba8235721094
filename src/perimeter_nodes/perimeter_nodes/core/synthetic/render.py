"""Pinhole rendering of a SynthScene: RGB with procedural textures, Lambert lighting, auto exposure,
vignetting and sensor noise; metric z-depth, semantic labels and world normals.

One ray per pixel centre (pixel (u, v) is at image coordinates (u, v), the convention of `Intrinsics`).
Rays are cast with direction K^-1 [u, v, 1] rotated into `map`, so the hit parameter is the z-depth.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d

from ..errors import InputError
from ..types import Intrinsics
from .mesh import LABEL_OTHER
from .scene import SynthScene

_LUMA_3 = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
_GAMMA_LUT_LEVELS = 4096
_LINEAR_TO_SRGB_LUT = np.power(np.linspace(0.0, 1.0, _GAMMA_LUT_LEVELS, dtype=np.float32), 1.0 / 2.2)


@dataclass(frozen=True, eq=False)
class RenderedView:
    """One rendered frame of H x W pixels.

    rgb_hw3: uint8 RGB; depth_hw: float32 metric z-depth along the optical axis in metres, 0 where
    no surface was hit; labels_hw: uint8 semantic code (0 other, 1 floor, 2 wall, 3 ceiling);
    normals_hw3: float32 unit surface normals in `map`, facing the camera (0 where no hit).
    """

    rgb_hw3: np.ndarray
    depth_hw: np.ndarray
    labels_hw: np.ndarray
    normals_hw3: np.ndarray


@dataclass(frozen=True)
class SensorModel:
    """Camera response. Noise levels are standard deviations in output units [0, 1] after gamma.

    read_noise: signal-independent noise; shot_noise: noise at full scale, growing with sqrt(signal);
    vignetting: relative darkening at the image corners; target_brightness: mean linear luminance
    auto exposure aims at; auto_exposure: 0 keeps the exposure fixed, 1 fully normalises brightness.
    """

    read_noise: float = 0.008
    shot_noise: float = 0.02
    vignetting: float = 0.25
    target_brightness: float = 0.22
    auto_exposure: float = 0.8


@dataclass(frozen=True, eq=False)
class RayHits:
    """Ray casting result of a view of H x W pixels.

    triangle_hw: int64 index of the hit triangle in scene.surfaces, -1 where nothing was hit;
    depth_hw: float32 z-depth in metres, inf where nothing was hit.
    """

    triangle_hw: np.ndarray
    depth_hw: np.ndarray


@lru_cache(maxsize=8)
def _camera_rays_3n(intrinsics: Intrinsics) -> np.ndarray:
    """float32 (3, H * W) ray directions K^-1 [u, v, 1] in the camera optical frame, row-major pixels."""
    u_w = (np.arange(intrinsics.width, dtype=np.float32) - intrinsics.cx) / intrinsics.fx
    v_h = (np.arange(intrinsics.height, dtype=np.float32) - intrinsics.cy) / intrinsics.fy
    rays_3hw = np.empty((3, intrinsics.height, intrinsics.width), dtype=np.float32)
    rays_3hw[0] = u_w[None, :]
    rays_3hw[1] = v_h[:, None]
    rays_3hw[2] = 1.0
    return rays_3hw.reshape(3, -1)


@lru_cache(maxsize=8)
def _ray_lengths_n(intrinsics: Intrinsics) -> np.ndarray:
    """float32 (H * W,) length of the pixel rays K^-1 [u, v, 1]."""
    return np.linalg.norm(_camera_rays_3n(intrinsics), axis=0)


@lru_cache(maxsize=8)
def _vignetting_n(intrinsics: Intrinsics, strength: float) -> np.ndarray:
    """float32 (H * W,) gain 1 - strength * r**2, r = 1 at the image corners."""
    rays_3n = _camera_rays_3n(intrinsics)
    r2_n = rays_3n[0] ** 2 + rays_3n[1] ** 2
    return (1.0 - strength * r2_n / r2_n.max()).astype(np.float32)


def _cast(scene: SynthScene, intrinsics: Intrinsics, world_T_cam: np.ndarray) -> tuple[np.ndarray, ...]:
    """(triangle_n int64 or -1, depth_n float32 or inf, directions_3n float32 in `map`) of the pixel rays."""
    world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
    if world_T_cam.shape != (4, 4) or not np.isfinite(world_T_cam).all():
        raise InputError(f'world_T_cam must be a finite 4x4 pose, got shape {world_T_cam.shape}')
    directions_3n = world_T_cam[:3, :3].astype(np.float32) @ _camera_rays_3n(intrinsics)
    rays_n6 = np.empty((directions_3n.shape[1], 6), dtype=np.float32)
    rays_n6[:, :3] = world_T_cam[:3, 3]
    rays_n6[:, 3:] = directions_3n.T
    hits = scene.raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays_n6))
    depth_n = hits['t_hit'].numpy()
    triangle_n = hits['primitive_ids'].numpy().astype(np.int64)
    triangle_n[~np.isfinite(depth_n)] = -1
    return triangle_n, depth_n, directions_3n


def cast_view(scene: SynthScene, intrinsics: Intrinsics, world_T_cam: np.ndarray) -> RayHits:
    """Cast one ray per pixel from the optical frame pose `world_T_cam` (4x4, camera -> `map`)."""
    triangle_n, depth_n, _ = _cast(scene, intrinsics, world_T_cam)
    shape = (intrinsics.height, intrinsics.width)
    return RayHits(triangle_n.reshape(shape), depth_n.reshape(shape))


def empty_floor_mask(outline_n2: np.ndarray, intrinsics: Intrinsics, world_T_cam: np.ndarray,
                     floor_z_m: float = 0.0) -> np.ndarray:
    """(H, W) bool: the pixels that would show the floor if the room were empty, the layout of the
    room's floor. A pixel's ray meets the floor plane z = floor_z_m inside the room before it
    leaves the outline (a simple polygon (n, 2) in `map` around the camera). Furniture, doors and
    windows do not count: where a sofa stands against a wall, the mask runs on to the wall's foot
    behind it, which is what the floor scan needs to place the wall."""
    return empty_floor_layout(outline_n2, intrinsics, world_T_cam, floor_z_m)[0]


def empty_floor_layout(outline_n2: np.ndarray, intrinsics: Intrinsics, world_T_cam: np.ndarray,
                       floor_z_m: float = 0.0, open_n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`empty_floor_mask` of an outline some of whose edges were not seen: (floor_hw, known_hw), (H, W)
    bool each. open_n (n,) bool marks edge i (vertex i to i + 1) as open, a gap the walls seen were
    closed across: a pixel whose ray meets the floor beyond an open edge is not known (it may be
    more floor), nor is any pixel of a camera outside the outline."""
    outline_n2 = np.asarray(outline_n2, dtype=np.float64)
    world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
    if outline_n2.ndim != 2 or outline_n2.shape[0] < 3 or outline_n2.shape[1] != 2:
        raise InputError(f'the outline must be (n >= 3, 2), got shape {outline_n2.shape}')
    open_n = np.zeros(len(outline_n2), bool) if open_n is None else np.asarray(open_n, bool)
    if open_n.shape != (len(outline_n2),):
        raise InputError(f'open_n must have one flag per outline edge ({len(outline_n2)}), got shape {open_n.shape}')
    directions_3n = world_T_cam[:3, :3] @ _camera_rays_3n(intrinsics).astype(np.float64)
    eye_3 = world_T_cam[:3, 3]
    down_n = directions_3n[2] < -1e-9
    horizontal_n = np.hypot(directions_3n[0], directions_3n[1])
    # horizontal distance from the camera to where each ray meets the floor
    floor_range_n = np.where(down_n, (floor_z_m - eye_3[2]) / np.where(down_n, directions_3n[2], -1.0), np.inf) \
        * horizontal_n
    unit_2n = directions_3n[:2] / np.maximum(horizontal_n, 1e-12)
    # and to the first outline edge along the ray's bearing (camera + s unit = a + u (b - a), u in [0, 1): a
    # ray through a corner crosses the outline once)
    wall_range_n = np.full(directions_3n.shape[1], np.inf)
    wall_open_n = np.zeros(directions_3n.shape[1], bool)
    crossings_n = np.zeros(directions_3n.shape[1], np.int64)
    for a_2, b_2, edge_open in zip(outline_n2, np.roll(outline_n2, -1, axis=0), open_n):
        edge_2 = b_2 - a_2
        rel_2 = a_2 - eye_3[:2]
        det_n = unit_2n[1] * edge_2[0] - unit_2n[0] * edge_2[1]
        ok_n = np.abs(det_n) > 1e-12
        det_n = np.where(ok_n, det_n, 1.0)
        s_n = (rel_2[1] * edge_2[0] - rel_2[0] * edge_2[1]) / det_n
        u_n = (unit_2n[0] * rel_2[1] - unit_2n[1] * rel_2[0]) / det_n
        hit_n = ok_n & (s_n > 0) & (u_n >= 0) & (u_n < 1)
        crossings_n += hit_n
        first_n = hit_n & (s_n < wall_range_n)
        wall_range_n = np.where(first_n, s_n, wall_range_n)
        wall_open_n = np.where(first_n, edge_open, wall_open_n)
    floor_n = down_n & (floor_range_n < wall_range_n)
    # a camera inside a simple polygon sees each bearing cross its outline an odd number of times
    inside = np.median(crossings_n[horizontal_n > 1e-9] % 2) == 1 if np.any(horizontal_n > 1e-9) else False
    known_n = ~(down_n & ~floor_n & wall_open_n) if inside else np.zeros_like(floor_n)
    shape = (intrinsics.height, intrinsics.width)
    return floor_n.reshape(shape), known_n.reshape(shape)


def render(scene: SynthScene, intrinsics: Intrinsics, world_T_cam: np.ndarray, rng: np.random.Generator | None = None,
           noise: bool = True, exposure: float = 1.0, sensor: SensorModel = SensorModel()) -> RenderedView:
    """Render the view of a camera at `world_T_cam` (optical frame -> `map`, 4x4).

    rng draws the sensor noise (a fixed default stream when None, so renders are reproducible);
    `exposure` scales the auto-exposed brightness (1 = nominal).
    """
    h, w = intrinsics.height, intrinsics.width
    triangle_n, depth_n, directions_3n = _cast(scene, intrinsics, world_T_cam)
    hit_n = triangle_n >= 0
    triangle_n = np.where(hit_n, triangle_n, 0)          # shade misses as triangle 0, blank them afterwards
    depth_n = np.where(hit_n, depth_n, np.float32(0.0))
    points_3n = world_T_cam[:3, 3:4].astype(np.float32) + depth_n * directions_3n

    normals_3n = scene.normals_3t.take(triangle_n, axis=1)
    ray_dot_n = _dot(normals_3n, directions_3n)
    normals_3n *= np.where(ray_dot_n > 0, np.float32(-1.0), np.float32(1.0))
    # The footprint of a pixel in texels (geometric mean of its two extents) picks the mip level.
    ray_length_n = _ray_lengths_n(intrinsics)
    cosine_n = np.maximum(np.abs(ray_dot_n) / ray_length_n, np.float32(0.05))
    footprint_n = (depth_n * ray_length_n / np.float32(intrinsics.fx) / np.sqrt(cosine_n)
                   * scene.texels_per_m_t[triangle_n])
    level_n = np.clip(np.rint(np.log2(np.maximum(footprint_n, np.float32(1e-6)))), 0,
                      scene.textures.n_levels - 1).astype(np.int32)

    radiance_3n = _albedo_3n(scene, triangle_n, points_3n, level_n) * _irradiance_3n(scene, triangle_n, points_3n,
                                                                                      normals_3n)
    radiance_3n *= hit_n
    mean_luma = float(np.mean(_LUMA_3 @ radiance_3n)) + 1e-6
    gain = np.clip((sensor.target_brightness / mean_luma) ** sensor.auto_exposure, 0.25, 8.0) * exposure
    radiance_3n *= np.float32(gain) * _vignetting_n(intrinsics, sensor.vignetting)
    srgb_3n = _LINEAR_TO_SRGB_LUT[(np.clip(radiance_3n, 0.0, 1.0) * (_GAMMA_LUT_LEVELS - 1)).astype(np.int32)]
    if noise:
        rng = np.random.default_rng(0) if rng is None else rng
        sigma_3n = np.sqrt(np.float32(sensor.read_noise ** 2) + np.float32(sensor.shot_noise ** 2) * srgb_3n)
        srgb_3n += sigma_3n * rng.standard_normal(srgb_3n.shape, dtype=np.float32)
    rgb_hw3 = np.clip(srgb_3n.T * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8).reshape(h, w, 3)

    labels_hw = np.where(hit_n, scene.surfaces.labels_t[triangle_n], LABEL_OTHER).astype(np.uint8).reshape(h, w)
    normals_hw3 = np.ascontiguousarray((normals_3n * hit_n).T).reshape(h, w, 3)
    return RenderedView(rgb_hw3, depth_n.reshape(h, w), labels_hw, normals_hw3)


def _dot(a_3n: np.ndarray, b_3n: np.ndarray) -> np.ndarray:
    """(n,) row-wise dot product of two (3, n) arrays."""
    return a_3n[0] * b_3n[0] + a_3n[1] * b_3n[1] + a_3n[2] * b_3n[2]


def _albedo_3n(scene: SynthScene, triangle_n: np.ndarray, points_3n: np.ndarray, level_n: np.ndarray) -> np.ndarray:
    """Bilinear lookup in mip level `level_n` of the linear albedo at world points on the given triangles."""
    map_8n = scene.texture_map_8t.take(triangle_n, axis=1)
    scale_n = np.ldexp(np.float32(1.0), -level_n).astype(np.float32)   # texels of level l per texel of level 0
    u_n = (_dot(points_3n, map_8n[0:3]) + map_8n[3]) * scale_n - np.float32(0.5)
    v_n = (_dot(points_3n, map_8n[4:7]) + map_8n[7]) * scale_n - np.float32(0.5)
    u0_n, v0_n = np.floor(u_n), np.floor(v_n)
    wu_n, wv_n = u_n - u0_n, v_n - v0_n
    u0_n, v0_n = u0_n.astype(np.int32), v0_n.astype(np.int32)
    side_n = np.int32(scene.textures.size) >> level_n
    wrap_n = side_n - 1                                                  # sides are powers of two
    base_n = scene.textures.offsets_ml[scene.surfaces.material_t[triangle_n], level_n]
    row0_n, row1_n = base_n + (v0_n & wrap_n) * side_n, base_n + ((v0_n + 1) & wrap_n) * side_n
    col0_n, col1_n = u0_n & wrap_n, (u0_n + 1) & wrap_n
    texels_3m = scene.textures.texels_3n
    top_3n = (1 - wu_n) * texels_3m.take(row0_n + col0_n, axis=1) + wu_n * texels_3m.take(row0_n + col1_n, axis=1)
    bottom_3n = (1 - wu_n) * texels_3m.take(row1_n + col0_n, axis=1) + wu_n * texels_3m.take(row1_n + col1_n, axis=1)
    return (1 - wv_n) * top_3n + wv_n * bottom_3n


def _irradiance_3n(scene: SynthScene, triangle_n: np.ndarray, points_3n: np.ndarray,
                   normals_3n: np.ndarray) -> np.ndarray:
    """Ambient plus Lambert point-light irradiance (no shadows); self-lit surfaces get their emission."""
    lighting = scene.lighting
    irradiance_3n = np.repeat(lighting.ambient_3[:, None], points_3n.shape[1], axis=1)
    for position_3, colour_3 in zip(lighting.positions_l3, lighting.colours_l3):
        to_light_3n = position_3[:, None] - points_3n
        distance_n = np.sqrt(_dot(to_light_3n, to_light_3n)) + np.float32(1e-6)
        cosine_n = np.maximum(_dot(to_light_3n, normals_3n) / distance_n, np.float32(0.0))
        irradiance_3n += colour_3[:, None] * (cosine_n / (1.0 + (distance_n / np.float32(lighting.falloff_m)) ** 2))
    emission_n = scene.surfaces.emission_t[triangle_n]
    return np.where(emission_n > 0, emission_n, irradiance_3n)
