"""Wall depth from where walls meet the floor and the ceiling, for depth maps that leave plain walls
empty (multi-view stereo on an RGB-only camera).

A wall column's foot (a wall pixel directly above floor pixels) seen by a camera of known pose lies
on the floor plane, so its ray meets that plane at the wall: no texture on the wall is needed, only
the labels and the floor height. The floor height comes from the depth of floor pixels (floors are
textured; stereo measures them well); the ceiling height from columns that show both the foot and
the top of the same wall. Straight runs of such contact points along the image give the wall's
vertical plane, and every wall pixel of the run's columns between the contact and the next non-wall
pixel gets the depth of its ray on that plane.

With the true labels and floor depth the fill covers 43-53 % of the wall pixels of three synthetic
rooms, 98-99 % of them within 3 % of the true depth; walls nearer than about 3 m show neither
contact in a 240-pixel-high image and keep their stereo depth (docs/pipeline.md, "Depth from a plain camera").
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, InputError
from ..geometry import pixel_rays
from ..types import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL


@dataclass(frozen=True)
class CompletionConfig:
    """min_run_px: wall pixels above and floor (ceiling) pixels below (above) a contact, at least.
    A straight run of contacts breaks at a column gap above max_gap_px or a jump of the contact
    point above max_jump_m, and is split where it bends by more than straight_tol_m; runs shorter
    than min_run_columns or whose points scatter from their line by more than max_residual_m
    (median) are not used. min_floor_pixels: floor pixels with depth a frame needs to measure the
    floor; min_ceiling_samples: columns with both contacts before the ceiling is used.
    history: per-frame level measurements kept (their median is the level).
    A floor contact counts only where the floor below it is confirmed by the depth: among the floor
    pixels with depth in the confirm_rows rows under it (and 2 columns either side), at least half
    lie within confirm_tolerance (relative) of the floor plane. A furniture top taken for floor, or
    floor seen through a doorway, is not. use_ceiling: also fill from the ceiling contacts (their
    ceiling cannot be confirmed that way: ceilings are plain). Depths in metres.
    """

    min_run_px: int = 3
    max_gap_px: int = 3
    max_jump_m: float = 0.15
    straight_tol_m: float = 0.05
    min_run_columns: int = 8
    max_residual_m: float = 0.02
    min_floor_pixels: int = 50
    min_ceiling_samples: int = 30
    history: int = 200
    confirm_rows: int = 12
    confirm_tolerance: float = 0.05
    use_ceiling: bool = True
    min_depth_m: float = 0.2
    max_depth_m: float = 12.0

    def __post_init__(self) -> None:
        counts = {k: getattr(self, k) for k in ('min_run_px', 'min_run_columns', 'min_floor_pixels',
                                                'min_ceiling_samples', 'history', 'confirm_rows')}
        lengths = {k: getattr(self, k) for k in ('max_jump_m', 'straight_tol_m', 'max_residual_m',
                                                 'confirm_tolerance')}
        if any(int(v) < 1 for v in counts.values()) or any(not v > 0 for v in lengths.values()) \
                or self.max_gap_px < 0 or not 0 < self.min_depth_m < self.max_depth_m:
            raise ConfigError(f'completion config {self}: counts must be >= 1, lengths > 0, max_gap_px >= 0 '
                              'and 0 < min_depth_m < max_depth_m')


def contact_rows(labels_hw: np.ndarray, level_label: int, min_run_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(cols, rows) of the columns with a wall/level contact: for LABEL_FLOOR the lowest wall pixel
    with min_run_px floor pixels below it, for LABEL_CEILING the highest wall pixel with
    min_run_px ceiling pixels above it."""
    h = labels_hw.shape[0]
    k = int(min_run_px)
    wall_hw, level_hw = labels_hw == LABEL_WALL, labels_hw == level_label
    if h <= k:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if level_label == LABEL_FLOOR:
        ok_hw = wall_hw[:h - k].copy()
        for j in range(1, k + 1):
            ok_hw &= level_hw[j:h - k + j]
        rows_w = h - k - 1 - np.argmax(ok_hw[::-1], axis=0)
    else:
        ok_hw = wall_hw[k:].copy()
        for j in range(1, k + 1):
            ok_hw &= level_hw[k - j:h - j]
        rows_w = np.argmax(ok_hw, axis=0) + k
    cols = np.flatnonzero(ok_hw.any(axis=0))
    return cols, rows_w[cols]


def contact_points(cols: np.ndarray, rows: np.ndarray, level_label: int, K_33: np.ndarray,
                   world_T_cam: np.ndarray, level_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(cols, xy (n, 2) in `map`) where the rays through the contacts (the pixel edge between the
    wall and the level) meet the plane z = level_z_m; contacts whose ray misses it are left out."""
    edge_rows = rows + (0.5 if level_label == LABEL_FLOOR else -0.5)
    _, ray_3n = pixel_rays(K_33, world_T_cam, edge_rows, cols)
    origin_3 = world_T_cam[:3, 3]
    with np.errstate(divide='ignore', invalid='ignore'):
        t_n = (level_z_m - origin_3[2]) / ray_3n[2]
    ok = np.isfinite(t_n) & (t_n > 0)
    return cols[ok], (origin_3[:2, None] + ray_3n[:2] * t_n)[:, ok].T


def confirmed_by_floor_depth(cols: np.ndarray, rows: np.ndarray, depth_hw: np.ndarray, labels_hw: np.ndarray,
                             K_33: np.ndarray, world_T_cam: np.ndarray, floor_z_m: float, n_rows: int,
                             tolerance: float) -> np.ndarray:
    """(n,) bool: the floor pixels with depth under floor contact (cols, rows), n_rows deep and 2
    columns either side, are mostly (at least half, at least one) within `tolerance` (relative) of
    the depth their ray has on the plane z = floor_z_m."""
    if len(cols) == 0:
        return np.zeros(0, bool)
    h, w = depth_hw.shape
    dr = np.arange(1, n_rows + 1)
    dc = np.arange(-2, 3)
    rr = (rows[:, None, None] + dr[None, :, None] + 0 * dc[None, None, :]).clip(0, h - 1)
    cc = (cols[:, None, None] + 0 * dr[None, :, None] + dc[None, None, :]).clip(0, w - 1)
    rr, cc = rr.reshape(len(cols), -1), cc.reshape(len(cols), -1)
    measured = (labels_hw[rr, cc] == LABEL_FLOOR) & (depth_hw[rr, cc] > 0)
    cam_3n, ray_3n = pixel_rays(K_33, world_T_cam, rr.ravel(), cc.ravel())
    with np.errstate(divide='ignore', invalid='ignore'):
        plane_z_n = (floor_z_m - world_T_cam[2, 3]) / ray_3n[2] * cam_3n[2]
    agree = measured & (np.abs(depth_hw[rr, cc] / plane_z_n.reshape(rr.shape) - 1.0) <= tolerance)
    n_measured = measured.sum(axis=1)
    return (n_measured > 0) & (2 * agree.sum(axis=1) >= n_measured)


def _split_bends(points_n2: np.ndarray, tol_m: float) -> list[tuple[int, int]]:
    """[start, end) index ranges of a polyline, split (Douglas-Peucker) where it leaves its chord by tol_m."""
    if len(points_n2) < 3:
        return [(0, len(points_n2))]
    chord_2 = points_n2[-1] - points_n2[0]
    length_m = float(np.linalg.norm(chord_2))
    if length_m < 1e-9:
        return [(0, len(points_n2))]
    normal_2 = np.array([-chord_2[1], chord_2[0]]) / length_m
    deviation_n = np.abs((points_n2 - points_n2[0]) @ normal_2)
    i = int(np.argmax(deviation_n))
    if deviation_n[i] <= tol_m:
        return [(0, len(points_n2))]
    return _split_bends(points_n2[:i + 1], tol_m) + [(a + i, b + i) for a, b in _split_bends(points_n2[i:], tol_m)]


def straight_runs(cols: np.ndarray, points_n2: np.ndarray,
                  config: CompletionConfig) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(cols, centre_2, direction_2) of each straight run of contact points along the image."""
    if len(cols) == 0:
        return []
    breaks = np.flatnonzero((np.diff(cols) > config.max_gap_px + 1)
                            | (np.linalg.norm(np.diff(points_n2, axis=0), axis=1) > config.max_jump_m))
    runs = []
    for start, end in zip(np.r_[0, breaks + 1], np.r_[breaks + 1, len(cols)]):
        for a, b in _split_bends(points_n2[start:end], config.straight_tol_m):
            if b - a < config.min_run_columns:
                continue
            run_k2 = points_n2[start + a:start + b]
            centre_2 = run_k2.mean(axis=0)
            _, _, vt_22 = np.linalg.svd(run_k2 - centre_2)
            if np.median(np.abs((run_k2 - centre_2) @ vt_22[1])) > config.max_residual_m:
                continue
            runs.append((cols[start + a:start + b], centre_2, vt_22[0]))
    return runs


class WallCompleter:
    """Keeps the floor and ceiling heights of one stream and fills its wall pixels from contacts.

    Feed the frames of one stream in order (`complete` measures the levels from each frame first).
    """

    def __init__(self, config: CompletionConfig = CompletionConfig()) -> None:
        self.config = config
        self._floor_z = deque(maxlen=int(config.history))
        self._ceiling_z = deque(maxlen=int(config.history))
        self._ceiling_samples = 0

    def reset(self) -> None:
        self._floor_z.clear()
        self._ceiling_z.clear()
        self._ceiling_samples = 0

    @property
    def floor_z_m(self) -> float | None:
        """Floor height in `map` (metres), None until a frame showed enough floor with depth."""
        return float(np.median(self._floor_z)) if self._floor_z else None

    def floor_estimate(self) -> tuple[float, int, float] | None:
        """(floor height (m, `map`), frames that measured it, their median absolute deviation (m)),
        None until a frame showed enough floor with depth."""
        if not self._floor_z:
            return None
        samples = np.asarray(self._floor_z)
        z = float(np.median(samples))
        return z, len(samples), float(np.median(np.abs(samples - z)))

    @property
    def ceiling_z_m(self) -> float | None:
        """Ceiling height in `map` (metres), None until min_ceiling_samples columns showed both contacts."""
        if self._ceiling_samples < self.config.min_ceiling_samples:
            return None
        return float(np.median(self._ceiling_z))

    def _measure_floor(self, depth_hw: np.ndarray, labels_hw: np.ndarray, K_33: np.ndarray,
                       world_T_cam: np.ndarray) -> None:
        rows, cols = np.nonzero((labels_hw == LABEL_FLOOR) & (depth_hw > 0))
        if len(rows) >= self.config.min_floor_pixels:
            _, ray_3n = pixel_rays(K_33, world_T_cam, rows, cols)
            self._floor_z.append(float(np.median(world_T_cam[2, 3] + ray_3n[2] * depth_hw[rows, cols])))

    def contacts(self, depth_hw: np.ndarray, labels_hw: np.ndarray, K_33: np.ndarray,
                 world_T_cam: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """(cols, rows) per level label: the floor contacts that the floor depth confirms at the
        current floor height (needs one), and the ceiling contacts."""
        c = self.config
        cols, rows = contact_rows(labels_hw, LABEL_FLOOR, c.min_run_px)
        keep = confirmed_by_floor_depth(cols, rows, depth_hw, labels_hw, K_33, world_T_cam, self.floor_z_m,
                                        c.confirm_rows, c.confirm_tolerance)
        return {LABEL_FLOOR: (cols[keep], rows[keep]),
                LABEL_CEILING: contact_rows(labels_hw, LABEL_CEILING, c.min_run_px)}

    def _measure_ceiling(self, contacts: dict[int, tuple[np.ndarray, np.ndarray]], K_33: np.ndarray,
                         world_T_cam: np.ndarray) -> None:
        floor_cols, floor_xy = contact_points(*contacts[LABEL_FLOOR], LABEL_FLOOR, K_33, world_T_cam, self.floor_z_m)
        ceiling_cols, ceiling_rows = contacts[LABEL_CEILING]
        both, i_floor, i_ceiling = np.intersect1d(floor_cols, ceiling_cols, return_indices=True)
        if len(both) == 0:
            return
        _, ray_3n = pixel_rays(K_33, world_T_cam, ceiling_rows[i_ceiling] - 0.5, both)
        distance_n = np.linalg.norm(floor_xy[i_floor] - world_T_cam[:2, 3], axis=1)
        height_n = world_T_cam[2, 3] + distance_n * ray_3n[2] / np.linalg.norm(ray_3n[:2], axis=0)
        self._ceiling_z.append(float(np.median(height_n)))
        self._ceiling_samples += len(both)

    def wall_depth(self, depth_hw: np.ndarray, labels_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray,
                   contacts: dict[int, tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
        """float32 (H, W) depth in metres (0 = none) of the wall pixels the contacts reach, at the
        current levels; depth_hw (the frame's own depth) confirms the floor contacts, unless they
        are given (`contacts`, as that method returns them)."""
        h, w = labels_hw.shape
        filled_hw = np.zeros((h, w), np.float32)
        wall_hw = labels_hw == LABEL_WALL
        row_h1 = np.arange(h)[:, None]
        origin_3 = world_T_cam[:3, 3]
        c = self.config
        for level_label, level_z in ((LABEL_FLOOR, self.floor_z_m),
                                     (LABEL_CEILING, self.ceiling_z_m if c.use_ceiling else None)):
            if level_z is None:
                continue
            if contacts is None:
                contacts = self.contacts(depth_hw, labels_hw, K_33, world_T_cam)
            cols, rows = contacts[level_label]
            row_of_col = np.full(w, -1)
            row_of_col[cols] = rows
            for run_cols, centre_2, direction_2 in straight_runs(
                    *contact_points(cols, rows, level_label, K_33, world_T_cam, level_z), self.config):
                contact_c = row_of_col[run_cols][None, :]
                wall_hc = wall_hw[:, run_cols]
                if level_label == LABEL_FLOOR:     # the wall pixels from the contact up to the first non-wall one
                    blocked = (~wall_hc) & (row_h1 < contact_c)
                    first_c = np.where(blocked.any(axis=0), h - 1 - np.argmax(blocked[::-1], axis=0), -1) + 1
                    in_run_hc = (row_h1 >= first_c) & (row_h1 <= contact_c)
                else:
                    blocked = (~wall_hc) & (row_h1 > contact_c)
                    last_c = np.where(blocked.any(axis=0), np.argmax(blocked, axis=0), h)
                    in_run_hc = (row_h1 >= contact_c) & (row_h1 < last_c)
                rr, cc = np.nonzero(in_run_hc)
                cc = run_cols[cc]
                cam_3n, ray_3n = pixel_rays(K_33, world_T_cam, rr, cc)
                normal_2 = np.array([-direction_2[1], direction_2[0]])
                with np.errstate(divide='ignore', invalid='ignore'):
                    z_n = ((centre_2 - origin_3[:2]) @ normal_2) / (normal_2 @ ray_3n[:2]) * cam_3n[2]
                ok = np.isfinite(z_n) & (z_n >= c.min_depth_m) & (z_n <= c.max_depth_m)
                current = filled_hw[rr[ok], cc[ok]]
                filled_hw[rr[ok], cc[ok]] = np.where(current > 0, np.minimum(current, z_n[ok]), z_n[ok])
        return filled_hw

    def complete(self, depth_hw: np.ndarray, labels_hw: np.ndarray, K_33: np.ndarray,
                 world_T_cam: np.ndarray) -> np.ndarray:
        """depth_hw (float32 (H, W) metres, 0 = none) with its wall pixels replaced by the contact
        depth where the contacts reach them; labels_hw (H, W) uint8 of the same frame."""
        depth_hw = np.asarray(depth_hw, dtype=np.float32)
        labels_hw = np.asarray(labels_hw)
        if depth_hw.shape != labels_hw.shape:
            raise InputError(f'depth {depth_hw.shape} and labels {labels_hw.shape} differ in size: label the '
                             'depth image itself')
        K_33, world_T_cam = np.asarray(K_33, np.float64), np.asarray(world_T_cam, np.float64)
        self._measure_floor(depth_hw, labels_hw, K_33, world_T_cam)
        if self.floor_z_m is None:
            return depth_hw
        contacts = self.contacts(depth_hw, labels_hw, K_33, world_T_cam)
        self._measure_ceiling(contacts, K_33, world_T_cam)
        contact_hw = self.wall_depth(depth_hw, labels_hw, K_33, world_T_cam, contacts)
        return np.where(contact_hw > 0, contact_hw, depth_hw).astype(np.float32)
