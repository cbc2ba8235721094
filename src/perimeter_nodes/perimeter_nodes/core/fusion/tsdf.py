"""TSDF fusion of wall-masked depth with Open3D's ScalableTSDFVolume (CPU), and extraction of
the fused wall surface as points in the world frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ..config import setting
from ..errors import InputError
from ..types import Intrinsics


@dataclass(frozen=True)
class TsdfConfig:
    """voxel_size_m: TSDF voxel edge; truncation_m: SDF truncation distance; max_depth_m: depth
    beyond this is not integrated; min_depth_m: nor below this."""

    voxel_size_m: float = setting(0.04, 'TSDF voxel edge (m)', (0.005, 0.5))
    truncation_m: float = setting(0.12, 'SDF truncation distance (m)', (0.01, 2.0))
    max_depth_m: float = setting(6.0, 'depth beyond this is not fused (m)', (0.5, 50.0))
    min_depth_m: float = setting(0.3, 'depth below this is not fused (m)', (0.0, 5.0))

    def __post_init__(self) -> None:
        if not (0 < self.voxel_size_m < self.truncation_m):
            raise InputError(f'TSDF needs 0 < voxel_size_m ({self.voxel_size_m}) < truncation_m ({self.truncation_m})')
        if not (0 <= self.min_depth_m < self.max_depth_m):
            raise InputError(f'TSDF needs 0 <= min_depth_m < max_depth_m, got {self.min_depth_m}, {self.max_depth_m}')


class TsdfFuser:
    """Integrates (depth, mask, pose) frames; `wall_points()` extracts the fused surface."""

    def __init__(self, config: TsdfConfig = TsdfConfig()):
        self.config = config
        self.frames_integrated = 0
        self.reset()

    def reset(self) -> None:
        c = self.config
        self._volume = o3d.pipelines.integration.ScalableTSDFVolume(
            voxel_length=c.voxel_size_m, sdf_trunc=c.truncation_m,
            color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor)
        self.frames_integrated = 0

    def masked_depth(self, depth_hw: np.ndarray, mask_hw: np.ndarray | None = None) -> np.ndarray:
        """The (H, W) float32 depth (metres) that `integrate` fuses: 0 outside mask_hw and outside
        [min_depth_m, max_depth_m]."""
        c = self.config
        depth = np.where((depth_hw >= c.min_depth_m) & (depth_hw <= c.max_depth_m), depth_hw, 0).astype(np.float32)
        if mask_hw is not None:
            depth[~mask_hw] = 0
        return depth

    def integrate(self, depth_hw: np.ndarray, intrinsics: Intrinsics, world_T_cam: np.ndarray,
                  mask_hw: np.ndarray | None = None) -> int:
        """Fuse the depth (metres, 0 = none) of pixels where mask_hw is true. Returns pixels fused."""
        if depth_hw.shape != (intrinsics.height, intrinsics.width):
            raise InputError(f'depth is {depth_hw.shape[1]}x{depth_hw.shape[0]} but camera_info says '
                             f'{intrinsics.width}x{intrinsics.height}')
        c = self.config
        depth = self.masked_depth(depth_hw, mask_hw)
        n = int(np.count_nonzero(depth))
        if n == 0:
            return 0
        h, w = depth.shape
        color = o3d.geometry.Image(np.zeros((h, w, 3), np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, o3d.geometry.Image(depth), depth_scale=1.0, depth_trunc=c.max_depth_m,
            convert_rgb_to_intensity=False)
        intr = o3d.camera.PinholeCameraIntrinsic(w, h, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
        self._volume.integrate(rgbd, intr, np.linalg.inv(world_T_cam))
        self.frames_integrated += 1
        return n

    def wall_points(self) -> np.ndarray:
        """The fused surface as (N, 3) float64 world points in metres."""
        if self.frames_integrated == 0:
            return np.zeros((0, 3))
        return np.asarray(self._volume.extract_point_cloud().points, dtype=np.float64)
