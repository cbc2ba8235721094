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
    hit_hw = hits.triangle_hw >= 0
    triangle_k = hits.triangle_hw[hit_hw]
    rays_k6 = hits.rays_hw6[hit_hw]
    depth_k = hits.depth_hw[hit_hw]
    points_k3 = rays_k6[:, :3] + depth_k[:, None] * rays_k6[:, 3:]

    normals_k3 = scene.normals_t3[triangle_k]
    facing_away_k = np.einsum('kc,kc->k', normals_k3, rays_k6[:, 3:]) > 0
    normals_k3[facing_away_k] *= -1.0

    radiance_k3 = _albedo_k3(scene, triangle_k, points_k3) * _irradiance_k3(scene, triangle_k, points_k3, normals_k3)
    radiance_hw3 = np.zeros((h, w, 3), dtype=np.float32)
    radiance_hw3[hit_hw] = radiance_k3
    mean_luma = float(np.mean(radiance_hw3 @ _LUMA_3)) + 1e-6
    gain = np.clip((sensor.target_brightness / mean_luma) ** sensor.auto_exposure, 0.25, 8.0) * exposure
    radiance_hw3 *= (gain * _vignetting_hw(intrinsics, sensor.vignetting))[:, :, None]
    levels_hw3 = (np.clip(radiance_hw3, 0.0, 1.0) * (_GAMMA_LUT_LEVELS - 1)).astype(np.int32)
    srgb_hw3 = _LINEAR_TO_SRGB_LUT[levels_hw3]
    if noise:
        rng = np.random.default_rng(0) if rng is None else rng
        sigma_hw3 = np.sqrt(sensor.read_noise ** 2 + sensor.shot_noise ** 2 * srgb_hw3)
        srgb_hw3 += sigma_hw3 * rng.standard_normal((h, w, 3), dtype=np.float32)
    rgb_hw3 = np.clip(srgb_hw3 * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)

    depth_hw = np.zeros((h, w), dtype=np.float32)
    depth_hw[hit_hw] = depth_k
    labels_hw = np.full((h, w), LABEL_OTHER, dtype=np.uint8)
    labels_hw[hit_hw] = scene.surfaces.labels_t[triangle_k]
    normals_hw3 = np.zeros((h, w, 3), dtype=np.float32)
    normals_hw3[hit_hw] = normals_k3
    return RenderedView(rgb_hw3, depth_hw, labels_hw, normals_hw3)


def _albedo_k3(scene: SynthScene, triangle_k: np.ndarray, points_k3: np.ndarray) -> np.ndarray:
    """Bilinear texture lookup of linear albedo at world points on the given triangles."""
    surfaces = scene.surfaces
    size = scene.textures_mtt3.shape[1]
    relative_k3 = points_k3 - surfaces.texture_origin_t3[triangle_k]
    u_k = np.einsum('kc,kc->k', relative_k3, surfaces.texture_u_t3[triangle_k]) - 0.5
    v_k = np.einsum('kc,kc->k', relative_k3, surfaces.texture_v_t3[triangle_k]) - 0.5
    material_k = surfaces.material_t[triangle_k]
    tiling_k = scene.tiling_m[material_k]
    u0_k, v0_k = np.floor(u_k), np.floor(v_k)
    wu_k, wv_k = (u_k - u0_k)[:, None], (v_k - v0_k)[:, None]
    u0_k, v0_k = u0_k.astype(np.int64), v0_k.astype(np.int64)

    def texel_index(uu_k: np.ndarray, vv_k: np.ndarray) -> np.ndarray:
        uu_k = np.where(tiling_k, uu_k % size, np.clip(uu_k, 0, size - 1))
        vv_k = np.where(tiling_k, vv_k % size, np.clip(vv_k, 0, size - 1))
        return (material_k * size + vv_k) * size + uu_k

    texels_n3 = scene.textures_mtt3.reshape(-1, 3)
    top_k3 = (1 - wu_k) * texels_n3[texel_index(u0_k, v0_k)] + wu_k * texels_n3[texel_index(u0_k + 1, v0_k)]
    bottom_k3 = (1 - wu_k) * texels_n3[texel_index(u0_k, v0_k + 1)] + wu_k * texels_n3[texel_index(u0_k + 1, v0_k + 1)]
    return (1 - wv_k) * top_k3 + wv_k * bottom_k3


def _irradiance_k3(scene: SynthScene, triangle_k: np.ndarray, points_k3: np.ndarray,
                   normals_k3: np.ndarray) -> np.ndarray:
    """Ambient plus Lambert point-light irradiance (no shadows); self-lit surfaces get their emission."""
    lighting = scene.lighting
    irradiance_k3 = np.broadcast_to(lighting.ambient_3, points_k3.shape).copy()
    for position_3, colour_3 in zip(lighting.positions_l3, lighting.colours_l3):
        to_light_k3 = position_3 - points_k3
        distance_k = np.linalg.norm(to_light_k3, axis=1) + 1e-6
        cosine_k = np.maximum(np.einsum('kc,kc->k', to_light_k3, normals_k3) / distance_k, 0.0)
        irradiance_k3 += (cosine_k / (1.0 + (distance_k / lighting.falloff_m) ** 2))[:, None] * colour_3
    emission_k = scene.surfaces.emission_t[triangle_k]
    self_lit_k = emission_k > 0
    irradiance_k3[self_lit_k] = emission_k[self_lit_k, None]
    return irradiance_k3
