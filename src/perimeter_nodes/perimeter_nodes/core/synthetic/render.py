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
    depth_hw: float32 z-depth in metres (inf where no hit); rays_hw6: float32 [origin, direction]
    in `map` of each pixel ray, the direction scaled to unit z in the camera frame.
    """

    triangle_hw: np.ndarray
    depth_hw: np.ndarray
    rays_hw6: np.ndarray


@lru_cache(maxsize=8)
def _camera_rays_hw3(intrinsics: Intrinsics) -> np.ndarray:
    """float32 (H, W, 3) ray directions K^-1 [u, v, 1] in the camera optical frame."""
    u_w = (np.arange(intrinsics.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v_h = (np.arange(intrinsics.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    rays_hw3 = np.empty((intrinsics.height, intrinsics.width, 3), dtype=np.float32)
    rays_hw3[:, :, 0] = u_w[None, :]
    rays_hw3[:, :, 1] = v_h[:, None]
    rays_hw3[:, :, 2] = 1.0
    return rays_hw3


@lru_cache(maxsize=8)
def _vignetting_hw(intrinsics: Intrinsics, strength: float) -> np.ndarray:
    """float32 (H, W) gain 1 - strength * r**2, r = 1 at the image corners."""
    rays_hw3 = _camera_rays_hw3(intrinsics)
    r2_hw = rays_hw3[:, :, 0] ** 2 + rays_hw3[:, :, 1] ** 2
    return (1.0 - strength * r2_hw / r2_hw.max()).astype(np.float32)


def cast_view(scene: SynthScene, intrinsics: Intrinsics, world_T_cam: np.ndarray) -> RayHits:
    """Cast one ray per pixel from the optical frame pose `world_T_cam` (4x4, camera -> `map`)."""
    world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
    if world_T_cam.shape != (4, 4) or not np.isfinite(world_T_cam).all():
        raise InputError(f'world_T_cam must be a finite 4x4 pose, got shape {world_T_cam.shape}')
    R_33 = world_T_cam[:3, :3].astype(np.float32)
    rays_hw6 = np.empty((intrinsics.height, intrinsics.width, 6), dtype=np.float32)
    rays_hw6[:, :, :3] = world_T_cam[:3, 3]
    rays_hw6[:, :, 3:] = _camera_rays_hw3(intrinsics) @ R_33.T
    hits = scene.raycaster.cast_rays(o3d.core.Tensor(rays_hw6))
    depth_hw = hits['t_hit'].numpy()
    triangle_hw = hits['primitive_ids'].numpy().astype(np.int64)
    triangle_hw[~np.isfinite(depth_hw)] = -1
    return RayHits(triangle_hw, depth_hw, rays_hw6)


def render(scene: SynthScene, intrinsics: Intrinsics, world_T_cam: np.ndarray, rng: np.random.Generator | None = None,
           noise: bool = True, exposure: float = 1.0, sensor: SensorModel = SensorModel()) -> RenderedView:
    """Render the view of a camera at `world_T_cam` (optical frame -> `map`, 4x4).

    rng draws the sensor noise (a fixed default stream when None, so renders are reproducible);
    `exposure` scales the auto-exposed brightness (1 = nominal).
    """
    hits = cast_view(scene, intrinsics, world_T_cam)
    h, w = intrinsics.height, intrinsics.width
    hit_n = (hits.triangle_hw >= 0).reshape(-1)
    triangle_n = np.where(hit_n, hits.triangle_hw.reshape(-1), 0)      # shade misses as triangle 0, then blank them
    depth_n = np.where(hit_n, hits.depth_hw.reshape(-1), 0.0).astype(np.float32)
    rays_n6 = hits.rays_hw6.reshape(-1, 6)
    points_n3 = rays_n6[:, :3] + depth_n[:, None] * rays_n6[:, 3:]

    normals_n3 = scene.normals_t3[triangle_n]
    ray_dot_n = np.einsum('nc,nc->n', normals_n3, rays_n6[:, 3:])
    normals_n3 *= np.where(ray_dot_n > 0, -1.0, 1.0).astype(np.float32)[:, None]
    # Texture footprint of a pixel in texels picks the mip level (geometric mean of its two extents).
    ray_length_n = _ray_lengths_n(intrinsics)
    cosine_n = np.maximum(np.abs(ray_dot_n) / ray_length_n, 0.05)
    footprint_texels_n = depth_n * ray_length_n / intrinsics.fx / np.sqrt(cosine_n) * scene.texels_per_m_t[triangle_n]
    level_n = np.clip(np.floor(np.log2(np.maximum(footprint_texels_n, 1e-6)) + 0.5), 0,
                      scene.textures.n_levels - 1).astype(np.int64)

    radiance_n3 = (_albedo_n3(scene, triangle_n, points_n3, level_n)
                   * _irradiance_n3(scene, triangle_n, points_n3, normals_n3)) * hit_n[:, None]
    mean_luma = float(np.mean(radiance_n3 @ _LUMA_3)) + 1e-6
    gain = np.clip((sensor.target_brightness / mean_luma) ** sensor.auto_exposure, 0.25, 8.0) * exposure
    radiance_n3 *= (gain * _vignetting_hw(intrinsics, sensor.vignetting)).reshape(-1, 1)
    levels_n3 = (np.clip(radiance_n3, 0.0, 1.0) * (_GAMMA_LUT_LEVELS - 1)).astype(np.int32)
    srgb_n3 = _LINEAR_TO_SRGB_LUT[levels_n3]
    if noise:
        rng = np.random.default_rng(0) if rng is None else rng
        sigma_n3 = np.sqrt(sensor.read_noise ** 2 + sensor.shot_noise ** 2 * srgb_n3)
        srgb_n3 += sigma_n3 * rng.standard_normal(srgb_n3.shape, dtype=np.float32)
    rgb_hw3 = np.clip(srgb_n3 * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8).reshape(h, w, 3)

    labels_hw = np.where(hit_n, scene.surfaces.labels_t[triangle_n], LABEL_OTHER).astype(np.uint8).reshape(h, w)
    normals_hw3 = (normals_n3 * hit_n[:, None]).reshape(h, w, 3)
    return RenderedView(rgb_hw3, depth_n.reshape(h, w), labels_hw, normals_hw3)


@lru_cache(maxsize=8)
def _ray_lengths_n(intrinsics: Intrinsics) -> np.ndarray:
    """float32 (H * W,) length of the pixel rays K^-1 [u, v, 1]."""
    return np.linalg.norm(_camera_rays_hw3(intrinsics), axis=2).reshape(-1)


def _albedo_n3(scene: SynthScene, triangle_n: np.ndarray, points_n3: np.ndarray, level_n: np.ndarray) -> np.ndarray:
    """Bilinear lookup in mip level `level_n` of the linear albedo at world points on the given triangles."""
    map_n8 = scene.texture_map_t8[triangle_n]
    scale_n = np.ldexp(np.float32(1.0), -level_n).astype(np.float32)   # texels of level l per texel of level 0
    u_n = (np.einsum('nc,nc->n', points_n3, map_n8[:, 0:3]) + map_n8[:, 3]) * scale_n - 0.5
    v_n = (np.einsum('nc,nc->n', points_n3, map_n8[:, 4:7]) + map_n8[:, 7]) * scale_n - 0.5
    u0_n, v0_n = np.floor(u_n), np.floor(v_n)
    wu_n1, wv_n1 = (u_n - u0_n)[:, None], (v_n - v0_n)[:, None]
    u0_n, v0_n = u0_n.astype(np.int64), v0_n.astype(np.int64)
    side_n = scene.textures.size >> level_n
    wrap_n = side_n - 1                                                  # sides are powers of two
    base_n = scene.textures.offsets_ml[scene.surfaces.material_t[triangle_n], level_n]
    row0_n, row1_n = base_n + (v0_n & wrap_n) * side_n, base_n + ((v0_n + 1) & wrap_n) * side_n
    col0_n, col1_n = u0_n & wrap_n, (u0_n + 1) & wrap_n
    texels_m3 = scene.textures.texels_n3
    top_n3 = (1 - wu_n1) * texels_m3.take(row0_n + col0_n, axis=0) + wu_n1 * texels_m3.take(row0_n + col1_n, axis=0)
    bottom_n3 = (1 - wu_n1) * texels_m3.take(row1_n + col0_n, axis=0) + wu_n1 * texels_m3.take(row1_n + col1_n, axis=0)
    return (1 - wv_n1) * top_n3 + wv_n1 * bottom_n3


def _irradiance_n3(scene: SynthScene, triangle_n: np.ndarray, points_n3: np.ndarray,
                   normals_n3: np.ndarray) -> np.ndarray:
    """Ambient plus Lambert point-light irradiance (no shadows); self-lit surfaces get their emission."""
    lighting = scene.lighting
    irradiance_n3 = np.broadcast_to(lighting.ambient_3, points_n3.shape).copy()
    for position_3, colour_3 in zip(lighting.positions_l3, lighting.colours_l3):
        to_light_n3 = position_3 - points_n3
        distance_n = np.sqrt(np.einsum('nc,nc->n', to_light_n3, to_light_n3)) + 1e-6
        cosine_n = np.maximum(np.einsum('nc,nc->n', to_light_n3, normals_n3) / distance_n, 0.0)
        irradiance_n3 += (cosine_n / (1.0 + (distance_n / lighting.falloff_m) ** 2))[:, None] * colour_3
    emission_n = scene.surfaces.emission_t[triangle_n]
    return np.where(emission_n[:, None] > 0, emission_n[:, None], irradiance_n3)
