"""Geometric floor/wall/ceiling labelling from metric depth and the gravity given by the pose.

Surface normals come from the back-projected point map; vertical surfaces are walls, horizontal
ones are floor (the lowest level seen), ceiling (the highest) or other (tables, shelves). The
floor and ceiling heights are tracked across frames, so a frame that does not see the floor
still knows where it is.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..config import setting
from ..types import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL


@dataclass(frozen=True)
class GeometricSegConfig:
    """vertical_max_abs_nz: |n_z| below which a surface counts as vertical (0.26 ~ 15 deg);
    horizontal_min_abs_nz: |n_z| above which it counts as horizontal; level_tolerance_m: distance
    from the floor/ceiling level still labelled floor/ceiling; min_level_fraction: fraction of
    the frame's horizontal pixels a level needs to count; wall_min_height_m: walls start this far
    above the floor (skirting, clutter at the floor); normal_step_px: pixel offset of the
    finite differences; max_depth_jump: relative depth change that marks an edge (no label);
    occluder_margin_m: a vertical surface nearer (horizontally) than the farthest vertical
    surface of its image column by more than this is furniture in front of a wall, not a wall
    (a full-height wall is never hidden from above); occluder_max_depth_m: vertical surfaces
    farther than this (seen through windows) do not count as that farthest surface."""

    vertical_max_abs_nz: float = setting(0.26, '|n_z| below which a surface is vertical (wall)', (0.0, 1.0))
    horizontal_min_abs_nz: float = setting(0.9, '|n_z| above which a surface is horizontal', (0.0, 1.0))
    level_tolerance_m: float = 0.12
    min_level_fraction: float = 0.05
    wall_min_height_m: float = setting(0.15, 'walls start this far above the floor (m)', (0.0, 2.0))
    normal_step_px: int = 2
    max_depth_jump: float = 0.08
    occluder_margin_m: float = 0.25
    occluder_max_depth_m: float = 8.0


def world_normals(depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray, step_px: int,
                  max_depth_jump: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel unit normals in the world frame, world points and a validity mask.

    depth_hw: (H, W) metres (0 = unknown). Returns normals_hw3, points_hw3 (world, metres), valid_hw.
    """
    h, w = depth_hw.shape
    z = cv2.medianBlur(depth_hw.astype(np.float32), 5)
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = np.stack([(u - K_33[0, 2]) * z / K_33[0, 0], (v - K_33[1, 2]) * z / K_33[1, 1], z], axis=-1)
    s = int(step_px)
    dx = np.zeros_like(pts)
    dy = np.zeros_like(pts)
    dx[:, s:-s] = pts[:, 2 * s:] - pts[:, :-2 * s]
    dy[s:-s] = pts[2 * s:] - pts[:-2 * s]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1)
    zx = np.zeros_like(z)
    zy = np.zeros_like(z)
    zx[:, s:-s] = np.abs(z[:, 2 * s:] - z[:, :-2 * s])
    zy[s:-s] = np.abs(z[2 * s:] - z[:-2 * s])
    valid = (z > 0) & (depth_hw > 0) & (norm > 1e-12) & (np.maximum(zx, zy) < max_depth_jump * np.maximum(z, 1e-3))
    valid[:, :s] = valid[:, -s:] = False
    valid[:s] = valid[-s:] = False
    n = n / np.maximum(norm, 1e-12)[..., None]
    R = world_T_cam[:3, :3]
    normals_w = n @ R.T
    points_w = pts @ R.T + world_T_cam[:3, 3]
    return normals_w.astype(np.float32), points_w.astype(np.float32), valid


def _track_level(current_m: float | None, seen_m: float, lower_wins: bool, same_m: float = 0.1) -> float:
    """Floor (lower_wins) or ceiling height: a level beyond the current one replaces it (a door
    lintel or table seen first is not the ceiling or floor); one within `same_m` refines it."""
    if current_m is None or (seen_m < current_m - same_m if lower_wins else seen_m > current_m + same_m):
        return seen_m
    if abs(seen_m - current_m) <= same_m:
        return 0.8 * current_m + 0.2 * seen_m
    return current_m


class GeometricSegmenter:
    """Labels frames 0 other, 1 floor, 2 wall, 3 ceiling; keeps floor/ceiling heights between frames."""

    def __init__(self, config: GeometricSegConfig = GeometricSegConfig()):
        self.config = config
        self.floor_z_m: float | None = None
        self.ceiling_z_m: float | None = None

    def reset(self) -> None:
        self.floor_z_m = self.ceiling_z_m = None

    def _update_levels(self, z_horizontal: np.ndarray, cam_z_m: float) -> None:
        c = self.config
        if z_horizontal.size < 50:
            return
        bins = np.arange(z_horizontal.min() - 0.05, z_horizontal.max() + 0.1, 0.05)
        if bins.size < 2:
            return
        hist, edges = np.histogram(z_horizontal, bins=bins)
        strong = np.nonzero(hist >= c.min_level_fraction * z_horizontal.size)[0]
        centres = 0.5 * (edges[:-1] + edges[1:])
        below = [centres[i] for i in strong if centres[i] < cam_z_m - 0.3]
        above = [centres[i] for i in strong if centres[i] > cam_z_m + 0.2]
        if below:
            self.floor_z_m = _track_level(self.floor_z_m, min(below), lower_wins=True)
        if above:
            self.ceiling_z_m = _track_level(self.ceiling_z_m, max(above), lower_wins=False)

    def segment(self, depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        """depth_hw (H, W) metres, K_33, world_T_cam 4x4 -> labels_hw uint8."""
        c = self.config
        normals, points, valid = world_normals(depth_hw, K_33, world_T_cam, c.normal_step_px, c.max_depth_jump)
        nz = np.abs(normals[..., 2])
        horizontal = valid & (nz > c.horizontal_min_abs_nz)
        vertical = valid & (nz < c.vertical_max_abs_nz)
        z = points[..., 2]
        self._update_levels(z[horizontal], float(world_T_cam[2, 3]))
        labels = np.full(depth_hw.shape, LABEL_OTHER, np.uint8)
        floor_z = self.floor_z_m
        if floor_z is not None:
            labels[horizontal & (np.abs(z - floor_z) < c.level_tolerance_m)] = LABEL_FLOOR
        if self.ceiling_z_m is not None:
            labels[horizontal & (np.abs(z - self.ceiling_z_m) < c.level_tolerance_m)] = LABEL_CEILING
        wall = vertical if floor_z is None else vertical & (z > floor_z + c.wall_min_height_m)
        labels[wall & ~self._occluders(wall, points, depth_hw, world_T_cam)] = LABEL_WALL
        return labels

    def _occluders(self, vertical_hw: np.ndarray, points_hw3: np.ndarray, depth_hw: np.ndarray,
                   world_T_cam: np.ndarray) -> np.ndarray:
        """Vertical pixels with a farther vertical surface elsewhere in their image column."""
        c = self.config
        range_hw = np.linalg.norm(points_hw3[..., :2] - world_T_cam[:2, 3], axis=-1)
        counted = vertical_hw & (depth_hw <= c.occluder_max_depth_m)
        farthest_w = np.where(counted, range_hw, 0.0).max(axis=0)
        return vertical_hw & (range_hw < farthest_w[None, :] - c.occluder_margin_m)
