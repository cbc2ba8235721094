"""Multi-view consistency of successive depth maps: a pixel of a new multi-view-stereo depth map is
kept only where a recent depth map of another keyframe, seeing the same point, measured the same depth.
Errors of plane-sweep stereo (repeated texture, occlusion, too little parallax) rarely repeat from two
different reference views, so this removes most of the gross outliers before they reach fusion."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError


@dataclass(frozen=True)
class ConsistencyConfig:
    """history: how many previous depth maps a new one is checked against.
    max_relative_difference: largest |z_seen - z_predicted| / z_predicted that counts as agreement.
    min_agreeing: how many previous depth maps must agree for a pixel to be kept."""

    history: int = setting(3,
                           'previous MVS depth maps a new one is checked against', (1, 20),
                           name='consistency_history')
    max_relative_difference: float = setting(0.05,
                                             'largest relative depth difference that confirms a pixel', (0.001, 0.5),
                                             name='consistency_max_relative_difference')
    min_agreeing: int = setting(1,
                                'previous depth maps that must confirm a pixel', (1, 20),
                                name='consistency_min_agreeing')

    def __post_init__(self) -> None:
        if not 1 <= int(self.min_agreeing) <= int(self.history):
            raise ConfigError(f'need 1 <= min_agreeing ({self.min_agreeing}) <= history ({self.history})')
        if not self.max_relative_difference > 0.0:
            raise ConfigError(f'max_relative_difference must be > 0, got {self.max_relative_difference}')


@dataclass(frozen=True)
class _DepthView:
    """A remembered depth map: depth_hw float32 (H, W) metres (0 = empty), K_33 its pinhole matrix
    (pixels), cam_T_world (4, 4) world -> its camera optical frame, metres."""

    depth_hw: np.ndarray
    K_33: np.ndarray
    cam_T_world: np.ndarray


class ConsistencyFilter:
    """Keeps the pixels of each new depth map that the last `config.history` depth maps confirm."""

    def __init__(self, config: ConsistencyConfig = ConsistencyConfig()) -> None:
        self.config = config
        self._views: deque[_DepthView] = deque(maxlen=int(config.history))

    def filter(self, depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        """The confirmed part of `depth_hw`; the unfiltered map is then remembered for the next ones.

        Args:
            depth_hw: float32 (H, W) depth along the optical axis, metres, 0 = empty.
            K_33: pinhole matrix of the (H, W) grid, pixels.
            world_T_cam: (4, 4) camera optical frame -> world, metres.

        Returns:
            float32 (H, W) metres: depth_hw where at least `min_agreeing` remembered maps agree, else 0
            (all 0 for the first map, which has nothing to be checked against).
        """
        depth_hw = np.asarray(depth_hw, dtype=np.float32)
        world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
        if depth_hw.ndim != 2 or world_T_cam.shape != (4, 4) or not np.all(np.isfinite(world_T_cam)):
            raise InputError(f'need an (H, W) depth map and a finite 4x4 world_T_cam, got {depth_hw.shape} and '
                             f'{world_T_cam.shape}')
        height, width = depth_hw.shape
        rows_k, cols_k = np.nonzero(depth_hw > 0)
        z_k = depth_hw[rows_k, cols_k].astype(np.float64)
        rays_3k = np.linalg.inv(K_33) @ np.stack([cols_k, rows_k, np.ones_like(z_k)])
        world_4k = world_T_cam @ np.vstack([rays_3k * z_k, np.ones_like(z_k)])
        agreeing_k = np.zeros(z_k.shape, dtype=np.int32)
        for view in self._views:
            seen_h, seen_w = view.depth_hw.shape
            cam_3k = (view.cam_T_world @ world_4k)[:3]
            z_pred_k = cam_3k[2]
            ahead_k = z_pred_k > 1e-6
            pixels_3k = view.K_33 @ cam_3k
            u_k = np.round(pixels_3k[0] / np.where(ahead_k, z_pred_k, 1.0)).astype(np.int64)
            v_k = np.round(pixels_3k[1] / np.where(ahead_k, z_pred_k, 1.0)).astype(np.int64)
            inside_k = ahead_k & (u_k >= 0) & (u_k < seen_w) & (v_k >= 0) & (v_k < seen_h)
            z_seen_k = np.zeros_like(z_k)
            z_seen_k[inside_k] = view.depth_hw[v_k[inside_k], u_k[inside_k]]
            agreeing_k += (z_seen_k > 0) & (np.abs(z_seen_k - z_pred_k)
                                            <= self.config.max_relative_difference * z_pred_k)
        self._views.append(_DepthView(depth_hw, np.asarray(K_33, dtype=np.float64), np.linalg.inv(world_T_cam)))
        kept_hw = np.zeros((height, width), dtype=np.float32)
        keep_k = agreeing_k >= int(self.config.min_agreeing)
        kept_hw[rows_k[keep_k], cols_k[keep_k]] = depth_hw[rows_k[keep_k], cols_k[keep_k]]
        return kept_hw
