"""Walls from where they stand on the floor: each labelled frame as a virtual laser scan, fused in a
2D evidence grid on the floor plane. Needs labels, the pose and the floor height, and no depth and
no baseline, so it works for a camera that only turns and on walls without texture.

An image column that shows floor and, above it, wall has a wall contact: the ray through the pixel
edge between them meets the floor plane z = floor_z_m at the foot of the wall. The same column's
floor pixels show that the floor between the camera and the contact is free: a wall there would
hide it (walls stand from the floor up). So a frame gives, per column, a range reading along a ray
on the floor plane, ending on a wall, or on something else (furniture: no wall reading, free space
up to it), or in floor up to the farthest floor pixel.

The grid keeps per cell its wall evidence, the frames that read a wall in it; the centroid of those
readings, each weighted by its range precision (one pixel of the contact moves a reading by
(h^2 + d^2) / (h f) at distance d from a camera h above the floor with focal length f), so the
points it gives are finer than the cells and near readings count more than far ones; and its free
evidence, the frames that saw the floor through it. A cell is wall when its wall evidence reaches
`min_wall_weight` frames and is at least `min_wall_fraction` of its wall + free evidence: a
mislabel in the middle of the room is seen through by later frames, a wall is not. Both count
frames, so the tests mean the same at any image size and range.

Readings are kept (pixel rows, columns, pose) in a bounded store, so the grid is rebuilt when the
floor height changes (an estimate that settles, or a new `floor_z_m`) or the map frame is corrected.

A wall is only a wall where the camera could have seen it. A contact labelled a few pixels too
high lands far beyond the wall it belongs to, and free space cannot erase it (nothing sees past the
wall); so `visible_wall_points` keeps only the wall cells that some viewpoint of the scan sees
unhidden by the grid's wall cells nearer to it: `visible_from`. A doorway hides too: the floor and
walls of a hall seen through an open door are read like the room's, and are not the room's
(`close_doorways`).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..config import setting
from ..errors import ConfigError, InputError
from ..geometry import pixel_rays, spaced_viewpoints
from ..perimeter.lines import fit_line
from ..types import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL

CEILING_SAMPLES_KEPT = 20_000
SCAN_ROWS = ('floor_wall_row_n', 'floor_free_row_n', 'ceiling_wall_row_n', 'ceiling_free_row_n')


@dataclass(frozen=True)
class FloorScanConfig:
    """cell_m: grid cell edge (m). column_stride_px: every so many image columns is read.
    min_run_px: floor pixels below (and wall pixels above) a wall contact, at least; also the
    floor run that ends a free reading. max_range_m: wall readings farther than this are not used
    (free space still is). range_sigma_ref_m: a reading with this range error (or less) for a
    1-pixel error of its contact has weight 1 in the cell centroids; farther ones weigh
    (ref / error)^2. free_margin_px: free space ends
    this many pixels of range error short of a reading. min_wall_weight / min_wall_fraction: the
    wall test of a cell in frames (module docstring). max_cells: the grid never grows beyond this many
    cells (readings beyond are dropped and counted). max_scans: readings of so many frames are
    kept for rebuilds (oldest dropped). layout_tolerance_m: a floor reading stands where it is at
    most this much farther than the layout's floor edge in its column (`scan_from_labels`).
    use_ceiling: also read walls where they meet the ceiling,
    at the ceiling height measured by min_ceiling_samples columns that show a wall from floor to
    ceiling (re-fused when that height moves by more than level_tolerance_m). wall_heights_m: heights above the floor at which each wall
    cell gives a point (the estimator's wall band). visibility_*: `visible_from` (a wall cell
    counts when it is at most visibility_tolerance_m behind the nearest occluder a viewpoint
    sees along its bearing, one of visibility_bearings; at most visibility_viewpoints viewpoints;
    an occluder cell needs visibility_min_neighbours occupied cells in its 3x3 block, itself
    included, so that a lone speck hides nothing). doorway_max_m / doorway_line_tolerance_m:
    `close_doorways` (0: off)."""

    cell_m: float = setting(0.05, 'cell edge of the floor-scan wall grid (m)', (0.01, 0.5), name='floor_scan_cell_m')
    column_stride_px: int = 2
    min_run_px: int = 3
    max_range_m: float = setting(8.0,
                                 'floor contacts farther than this are not used as walls (m)', (0.5, 50.0),
                                 name='floor_scan_max_range_m')
    range_sigma_ref_m: float = 0.05
    free_margin_px: float = 3.0
    min_wall_weight: float = setting(2.0,
                                     'wall evidence a floor-scan cell needs (readings, weighted by range error)',
                                     (0.01, 1000.0), name='floor_scan_min_wall_weight')
    min_wall_fraction: float = 0.5
    max_cells: int = 4_000_000
    layout_tolerance_m: float = 0.1
    max_scans: int = setting(4000,
                             'frames of readings kept to re-fuse the grid when the floor height or the map frame '
                             'changes',
                             (1, 100000), name='floor_scan_max_scans')
    use_ceiling: bool = True
    min_ceiling_samples: int = 200
    level_tolerance_m: float = 0.03
    wall_heights_m: tuple[float, ...] = (0.4, 1.0, 1.6)
    visibility_tolerance_m: float = 0.3
    visibility_bearings: int = 1024
    visibility_viewpoints: int = 48
    visibility_min_neighbours: int = 3
    doorway_max_m: float = setting(1.2,
                                   'a gap in a wall at most this wide, the wall running on in line on both sides, is '
                                   'a doorway: what is seen only through it is not a wall of the room (m; 0: off)',
                                   (0.0, 5.0), name='floor_scan_doorway_max_m')
    doorway_line_tolerance_m: float = 0.08

    def __post_init__(self) -> None:
        if not (self.cell_m > 0 and self.max_range_m > 0 and self.range_sigma_ref_m > 0 and self.min_wall_weight > 0
                and 0 < self.min_wall_fraction <= 1 and self.free_margin_px >= 0 and self.layout_tolerance_m >= 0
                and self.doorway_max_m >= 0 and self.doorway_line_tolerance_m > 0):
            raise ConfigError(f'floor scan config {self}: lengths and min_wall_weight must be > 0, '
                              'min_wall_fraction in (0, 1], free_margin_px, layout_tolerance_m and doorway_max_m >= 0')
        if min(int(self.column_stride_px), int(self.min_run_px), int(self.max_cells), int(self.max_scans),
               int(self.visibility_bearings), int(self.visibility_viewpoints)) < 1 \
                or not self.wall_heights_m or self.visibility_tolerance_m < 0:
            raise ConfigError(f'floor scan config {self}: counts must be >= 1 and wall_heights_m not empty')


@dataclass(frozen=True, eq=False)
class Scan:
    """The readings of one frame, in pixels (row coordinates of pixel edges, rows counted from
    the top, NaN: none): cols_n, the read columns; floor_wall_row_n, the edge between a wall and the
    floor below it; floor_free_row_n, the edge above the farthest floor pixel of the column's floor
    run; ceiling_wall_row_n / ceiling_free_row_n the same for the ceiling (edges below). With the
    pose and K they become rays on any floor and ceiling plane (`FloorScanMap._plane_readings`). spans_n:
    the column's wall runs unbroken between its ceiling and floor contacts (it measures the ceiling
    height). layout_free_row_n: the edge above the farthest floor pixel of the layout's floor run
    (NaN: no layout floor in the column), or None without a layout."""

    cols_n: np.ndarray
    floor_wall_row_n: np.ndarray
    floor_free_row_n: np.ndarray
    ceiling_wall_row_n: np.ndarray
    ceiling_free_row_n: np.ndarray
    spans_n: np.ndarray
    K_33: np.ndarray
    world_T_cam: np.ndarray
    layout_free_row_n: np.ndarray | None = None


def scan_from_labels(labels_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray,
                     config: FloorScanConfig = FloorScanConfig(), layout_floor_hw: np.ndarray | None = None) -> Scan:
    """The virtual scan of one frame's labels (H, W) uint8 (0 other, 1 floor, 2 wall, 3 ceiling):
    the floor readings from the bottom of each read column up, the ceiling readings from its top
    down (`_level_readings`).

    layout_floor_hw: (H, W) bool, the empty room's floor (a network's layout head), or None. Where
    given, the labels' floor ends, on the floor plane, layout_tolerance_m beyond the layout's floor
    edge in each column (applied when the scan is fused, where the floor height is known): a sofa's
    seat or a table top taken for floor is not the room's floor (its edge against the wall above
    would put the wall's foot far beyond the wall), nor is the floor seen through a doorway. The
    tolerance is in metres, not pixels, because the layout's edge is coarse (the network sees it at
    1/16 of its input): a few centimetres of floor before a near wall span many pixels, while at a
    far wall one pixel spans a decimetre or more."""
    labels_hw = np.asarray(labels_hw)
    if labels_hw.ndim != 2:
        raise InputError(f'labels must be (H, W), got shape {labels_hw.shape}')
    h, w = labels_hw.shape
    cols_n = np.arange(0, w, int(config.column_stride_px))
    layout_free_row_n = None
    if layout_floor_hw is not None:
        if layout_floor_hw.shape != labels_hw.shape:
            raise InputError(f'layout {layout_floor_hw.shape} and labels {labels_hw.shape} differ in size')
        layout_hc = np.where(layout_floor_hw[:, cols_n], np.uint8(LABEL_FLOOR), np.uint8(LABEL_OTHER))
        layout_free_row_n = h - _level_readings(layout_hc[::-1], LABEL_FLOOR, int(config.min_run_px))[1] - 0.5
    lab_hc = labels_hw[:, cols_n]
    floor_wall_n, floor_free_n = _level_readings(lab_hc[::-1], LABEL_FLOOR, int(config.min_run_px))
    ceiling_wall_n, ceiling_free_n = _level_readings(lab_hc, LABEL_CEILING, int(config.min_run_px))
    floor_wall_row_n, ceiling_wall_row_n = h - floor_wall_n - 0.5, ceiling_wall_n - 0.5
    # a column whose wall runs unbroken from the ceiling down to the floor measures the ceiling height
    spans_n = np.zeros(len(cols_n), bool)
    both = np.flatnonzero(np.isfinite(floor_wall_row_n) & np.isfinite(ceiling_wall_row_n))
    for j in both:
        top, bottom = int(ceiling_wall_row_n[j] + 0.5), int(floor_wall_row_n[j] + 0.5)
        spans_n[j] = bottom > top and (lab_hc[top:bottom, j] == LABEL_WALL).mean() >= 0.95
    return Scan(cols_n, floor_wall_row_n, h - floor_free_n - 0.5, ceiling_wall_row_n, ceiling_free_n - 0.5, spans_n,
                np.asarray(K_33, np.float64), np.asarray(world_T_cam, np.float64), layout_free_row_n)


def _level_readings(lab_hc: np.ndarray, level_label: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(wall_edge_n, free_edge_n) for label columns (H, C) ordered from the level's side (the
    bottom rows first for the floor): the level starts at the first run of k level pixels and goes
    on until a run of k other pixels begins; free_edge is the pixel edge beyond its farthest level
    pixel (index + 1 in that order), wall_edge the same edge where k wall pixels follow it; NaN
    where there is no level run (no wall after it)."""
    level_hc = lab_hc == level_label
    h, n = level_hc.shape
    wall_edge_n = np.full(n, np.nan)
    free_edge_n = np.full(n, np.nan)
    if h < k:
        return wall_edge_n, free_edge_n
    level_run_hc = _run_starts(level_hc, k)
    other_run_hc = _run_starts(~level_hc, k)
    has_level_n = level_run_hc.any(axis=0)
    start_n = np.argmax(level_run_hc, axis=0)
    rows_h1 = np.arange(h)[:, None]
    # the first run of k non-level pixels after the level's start ends it
    blocked_hc = other_run_hc & (rows_h1 > start_n[None, :])
    end_n = np.where(blocked_hc.any(axis=0), np.argmax(blocked_hc, axis=0), h)
    # its farthest level pixel: the last level pixel before end (end - 1 is one, unless end == h)
    last_hc = level_hc & (rows_h1 < end_n[None, :])
    top_n = h - 1 - np.argmax(last_hc[::-1], axis=0)
    wall_run_hc = _run_starts(lab_hc == LABEL_WALL, k)
    above_n = np.minimum(top_n + 1, h - 1)
    followed_by_wall_n = (top_n + 1 < h) & wall_run_hc[above_n, np.arange(n)]
    free_edge_n[has_level_n] = top_n[has_level_n] + 1.0
    wall = has_level_n & followed_by_wall_n
    wall_edge_n[wall] = top_n[wall] + 1.0
    return wall_edge_n, free_edge_n


def _on_plane(scan: Scan, rows_n: np.ndarray, level_z_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(offsets (n, 2) from the camera to where the rays through the scan's rows_n meet the plane
    z = level_z_m, their lengths (n,), whether the ray meets it (n,) bool; NaN rows: no)."""
    origin_z = scan.world_T_cam[2, 3]
    _, ray_3n = pixel_rays(scan.K_33, scan.world_T_cam, np.nan_to_num(rows_n, nan=0.0), scan.cols_n)
    with np.errstate(divide='ignore', invalid='ignore'):
        t_n = (level_z_m - origin_z) / ray_3n[2]
    ok = np.isfinite(rows_n) & np.isfinite(t_n) & (t_n > 0)
    ground_n2 = ray_3n[:2].T * np.where(ok, t_n, 0.0)[:, None]
    range_n = np.linalg.norm(ground_n2, axis=1)
    return ground_n2, range_n, ok & (range_n > 1e-6)


def layout_range_limit(scan: Scan, floor_z_m: float, config: FloorScanConfig = FloorScanConfig()) -> np.ndarray:
    """(n,) m: how far from the camera along each read column the scan's floor may reach on the
    floor plane z = floor_z_m: layout_tolerance_m beyond the layout's floor edge, 0 where the layout
    shows no floor, inf for a scan without a layout (`scan_from_labels`)."""
    if scan.layout_free_row_n is None:
        return np.full(len(scan.cols_n), np.inf)
    _, range_n, ok = _on_plane(scan, scan.layout_free_row_n, floor_z_m)
    return np.where(ok, range_n + config.layout_tolerance_m, 0.0)


def within_layout(scan: Scan, floor_z_m: float, config: FloorScanConfig = FloorScanConfig()) -> np.ndarray:
    """(n,) bool: the read columns whose floor contact the scan's layout lets stand on the floor
    plane z = floor_z_m (`layout_range_limit`); every column of a scan without a layout."""
    if scan.layout_free_row_n is None:
        return np.ones(len(scan.cols_n), bool)
    _, range_n, _ = _on_plane(scan, scan.floor_wall_row_n, floor_z_m)
    return range_n <= layout_range_limit(scan, floor_z_m, config)


def _run_starts(mask_hc: np.ndarray, k: int) -> np.ndarray:
    """(H, C) bool: rows where a run of k True pixels starts (going up the rows)."""
    h = mask_hc.shape[0]
    out = np.zeros_like(mask_hc, dtype=bool)
    if h < k:
        return out
    run = mask_hc[:h - k + 1].copy()
    for i in range(1, k):
        run &= mask_hc[i:h - k + 1 + i]
    out[:h - k + 1] = run
    return out


class FloorScanMap:
    """The fused 2D wall evidence of one stream's scans on the floor plane z = floor_z_m (`map`).

    `add(scan)` fuses a frame's readings (and stores them); `wall_points()` gives the wall cells as
    points for the perimeter stage. `set_floor_z(z)` re-fuses the stored scans on a new floor
    plane; `correct(new_T_old, before_stamp_ns)` moves the stored poses. Memory is bounded by
    max_cells and max_scans.
    """

    def __init__(self, config: FloorScanConfig = FloorScanConfig()) -> None:
        self.config = config
        self.floor_z_m: float | None = None
        self._ceiling_samples: deque[float] = deque(maxlen=CEILING_SAMPLES_KEPT)
        self._fused_ceiling_z_m: float | None = None
        self.scans: deque[tuple[int, Scan]] = deque(maxlen=int(config.max_scans))    # (stamp_ns, scan)
        self.dropped_readings = 0
        self.rebuilds = 0
        self.revision = 0                       # moves with every change of the grid
        self._clear_grid()

    def _clear_grid(self) -> None:
        self._origin_ij = np.zeros(2, np.int64)        # cell index of grid element [0, 0] (x, y)
        self._wall_w = np.zeros((0, 0))         # wall evidence: frames that read a wall here
        self._wall_sum_w = np.zeros((0, 0))     # summed weights of all readings, for the centroids
        self._free_w = np.zeros((0, 0))         # free passes (frames)
        self._wall_xy = np.zeros((0, 0, 2))     # weighted sums of the reading positions
        self.revision += 1

    def reset(self) -> None:
        self.scans.clear()
        self._ceiling_samples.clear()
        self._fused_ceiling_z_m = None
        self.dropped_readings = 0
        self._clear_grid()

    def set_floor_z(self, floor_z_m: float | None) -> None:
        """Use this floor height (m, `map`); the stored scans are re-fused when it changed."""
        if floor_z_m is not None and not np.isfinite(floor_z_m):
            raise InputError(f'floor height {floor_z_m} is not finite')
        if floor_z_m == self.floor_z_m:
            return
        self.floor_z_m = None if floor_z_m is None else float(floor_z_m)
        self.rebuild()

    def rebuild(self) -> None:
        self._clear_grid()
        if self.floor_z_m is not None:
            for _, scan in self.scans:
                self._fuse(scan)
        self.rebuilds += 1

    def correct(self, new_T_old: np.ndarray, before_stamp_ns: int | None = None) -> None:
        """Move the stored scans (all, or those stamped before before_stamp_ns) by new_T_old (4x4)
        and re-fuse."""
        new_T_old = np.asarray(new_T_old, np.float64)
        self.scans = deque(((stamp, replace(scan, world_T_cam=new_T_old @ scan.world_T_cam))
                            if before_stamp_ns is None or stamp < before_stamp_ns else (stamp, scan)
                            for stamp, scan in self.scans), maxlen=int(self.config.max_scans))
        self.rebuild()

    def viewpoints(self, spacing_m: float = 0.1) -> np.ndarray:
        """(k, 3) camera centres of the stored scans, one per spacing_m cell (`map`)."""
        if not self.scans:
            return np.zeros((0, 3))
        return spaced_viewpoints(np.array([scan.world_T_cam[:3, 3] for _, scan in self.scans]), spacing_m)

    @property
    def ceiling_z_m(self) -> float | None:
        """The ceiling height (m, `map`) the grid fuses ceiling readings at: the median of the
        measured heights once min_ceiling_samples columns measured it, None before."""
        return self._fused_ceiling_z_m

    def _update_ceiling(self) -> None:
        """Take the measured ceiling height once there are enough samples, and again (re-fusing
        the stored scans) when it moved by more than level_tolerance_m."""
        c = self.config
        if not c.use_ceiling or len(self._ceiling_samples) < c.min_ceiling_samples:
            return
        measured = float(np.median(self._ceiling_samples))
        if self._fused_ceiling_z_m is None or abs(measured - self._fused_ceiling_z_m) > c.level_tolerance_m:
            self._fused_ceiling_z_m = measured
            self.rebuild()

    def add(self, scan: Scan, stamp_ns: int = 0) -> None:
        """Fuse one frame's scan (when the floor height is known) and keep it for re-fusing."""
        self.scans.append((int(stamp_ns), scan))
        if self.floor_z_m is None:
            return
        self._measure_ceiling(scan)
        before = self.rebuilds
        self._update_ceiling()
        if self.rebuilds == before:     # a rebuild fused this scan already
            self._fuse(scan)

    @property
    def n_cells(self) -> int:
        return self._wall_w.size

    def _plane_readings(self, scan: Scan, wall_row_n: np.ndarray, free_row_n: np.ndarray, level_z_m: float,
                        with_layout: bool = False):
        """(wall_xy_n2 (NaN: none), wall_sigma_n (m), free_range_n (m, 0: none), dir_n2) of a scan's
        level readings on the plane z = level_z_m; free ranges end free_margin_px of range error
        short of the wall reading and at max_range_m. with_layout (the floor): readings end where
        the scan's layout lets them (`layout_range_limit`)."""
        c = self.config
        origin_3 = scan.world_T_cam[:3, 3]
        height_m = abs(origin_3[2] - level_z_m)
        if height_m < 1e-3:
            n = len(scan.cols_n)
            return np.full((n, 2), np.nan), np.full(n, np.inf), np.zeros(n), np.zeros((n, 2))
        focal_px = float(scan.K_33[1, 1])
        dir_n2 = np.zeros((len(scan.cols_n), 2))
        (wall_g, wall_r, wall_ok), (free_g, free_r, free_ok) = (_on_plane(scan, wall_row_n, level_z_m),
                                                                _on_plane(scan, free_row_n, level_z_m))
        for ground_n2, range_n, ok in ((wall_g, wall_r, wall_ok), (free_g, free_r, free_ok)):
            dir_n2[ok] = ground_n2[ok] / range_n[ok, None]
        sigma_n = (height_m ** 2 + wall_r ** 2) / (height_m * focal_px)
        wall_ok &= wall_r <= c.max_range_m
        if with_layout:
            limit_n = layout_range_limit(scan, level_z_m, c)
            wall_ok &= wall_r <= limit_n
            free_r = np.minimum(free_r, limit_n)
        wall_xy_n2 = np.where(wall_ok[:, None], origin_3[:2] + wall_g, np.nan)
        free_range_n = np.where(free_ok, np.minimum(free_r, c.max_range_m), 0.0)
        free_range_n = np.where(wall_ok, np.minimum(free_range_n, wall_r), free_range_n)
        margin_n = c.free_margin_px * (height_m ** 2 + free_range_n ** 2) / (height_m * focal_px)
        return wall_xy_n2, sigma_n, np.maximum(free_range_n - margin_n, 0.0), dir_n2

    def _measure_ceiling(self, scan: Scan) -> None:
        """Ceiling heights from the columns whose wall spans from the floor to the ceiling: the
        floor contact gives the wall's distance, the ceiling contact's ray its height there."""
        if self.floor_z_m is None or not scan.spans_n.any():
            return
        wall_xy_n2, _, _, _ = self._plane_readings(scan, scan.floor_wall_row_n, scan.floor_free_row_n, self.floor_z_m,
                                                   with_layout=True)
        j = np.flatnonzero(scan.spans_n & np.isfinite(wall_xy_n2[:, 0]))
        if not len(j):
            return
        origin_3 = scan.world_T_cam[:3, 3]
        distance_j = np.linalg.norm(wall_xy_n2[j] - origin_3[:2], axis=1)
        _, ray_3j = pixel_rays(scan.K_33, scan.world_T_cam, scan.ceiling_wall_row_n[j], scan.cols_n[j])
        height_j = origin_3[2] + distance_j * ray_3j[2] / np.linalg.norm(ray_3j[:2], axis=0)
        self._ceiling_samples.extend(height_j[height_j > origin_3[2]].tolist())

    def _fuse(self, scan: Scan) -> None:
        c = self.config
        levels = [(scan.floor_wall_row_n, scan.floor_free_row_n, self.floor_z_m, True)]
        if self.ceiling_z_m is not None:
            levels.append((scan.ceiling_wall_row_n, scan.ceiling_free_row_n, self.ceiling_z_m, False))
        origin_2 = scan.world_T_cam[:2, 3]
        free_cells, wall_cells, wall_weights, wall_xys = [], [], [], []
        for wall_row_n, free_row_n, level_z_m, with_layout in levels:
            wall_xy_n2, sigma_n, free_range_n, dir_n2 = self._plane_readings(scan, wall_row_n, free_row_n, level_z_m,
                                                                             with_layout)
            # free space: samples every half cell along each ray
            steps_n = np.floor(free_range_n / (0.5 * c.cell_m)).astype(np.int64)
            if steps_n.sum() > 0:
                ray_k = np.repeat(np.arange(len(steps_n)), steps_n)
                along_k = (np.arange(steps_n.sum()) - np.repeat(np.cumsum(steps_n) - steps_n, steps_n) + 0.5) \
                    * 0.5 * c.cell_m
                free_cells.append(self._cells(origin_2 + dir_n2[ray_k] * along_k[:, None]))
            ok = np.isfinite(wall_xy_n2[:, 0])
            wall_cells.append(self._cells(wall_xy_n2[ok]))
            wall_weights.append(np.minimum(1.0, (c.range_sigma_ref_m / np.maximum(sigma_n[ok], 1e-9)) ** 2))
            wall_xys.append(wall_xy_n2[ok])
        if free_cells:
            cells_k2 = np.concatenate(free_cells)
            self._accumulate(cells_k2, np.ones(len(cells_k2)), None)
        self._accumulate(np.concatenate(wall_cells), np.concatenate(wall_weights), np.concatenate(wall_xys))
        self.revision += 1

    def _cells(self, xy_k2: np.ndarray) -> np.ndarray:
        return np.floor(xy_k2 / self.config.cell_m).astype(np.int64)

    def _grow(self, lo_2: np.ndarray, hi_2: np.ndarray) -> bool:
        """Make the grid cover cells lo..hi (inclusive); False (unchanged) when that exceeds max_cells."""
        shape_2 = np.array(self._wall_w.shape[::-1], np.int64)      # (nx, ny)
        if shape_2.prod() > 0:
            lo_2 = np.minimum(lo_2, self._origin_ij)
            hi_2 = np.maximum(hi_2, self._origin_ij + shape_2 - 1)
        new_shape_2 = hi_2 - lo_2 + 1
        if np.array_equal(lo_2, self._origin_ij) and np.array_equal(new_shape_2, shape_2):
            return True
        if int(new_shape_2.prod()) > self.config.max_cells:
            return False
        # grow by a margin, to not reallocate every frame
        pad = 40
        lo_2, hi_2 = lo_2 - pad, hi_2 + pad
        if int((hi_2 - lo_2 + 1).prod()) > self.config.max_cells:
            lo_2, hi_2 = lo_2 + pad, hi_2 - pad
        nx, ny = (hi_2 - lo_2 + 1)
        off_x, off_y = self._origin_ij - lo_2
        grids = []
        oy, ox = self._wall_w.shape
        for old in (self._wall_w, self._wall_sum_w, self._free_w, self._wall_xy):
            new = np.zeros((ny, nx, *old.shape[2:]))
            if oy and ox:
                new[off_y:off_y + oy, off_x:off_x + ox] = old
            grids.append(new)
        self._wall_w, self._wall_sum_w, self._free_w, self._wall_xy = grids
        self._origin_ij = lo_2
        return True

    def _accumulate(self, cells_k2: np.ndarray, weight_k: np.ndarray, wall_xy_k2: np.ndarray | None) -> None:
        """Add one frame's wall readings (weights weight_k at points wall_xy_k2, for the centroids)
        or, with wall_xy_k2 None, its free passes to the cells (k, 2). A frame adds at most 1 to
        a cell's wall or free evidence."""
        if not len(cells_k2):
            return
        if not self._grow(cells_k2.min(axis=0), cells_k2.max(axis=0)):
            # keep what fits the current grid; the rest is counted
            shape_2 = np.array(self._wall_w.shape[::-1])
            inside = np.all((cells_k2 >= self._origin_ij) & (cells_k2 < self._origin_ij + shape_2), axis=1) \
                if shape_2.prod() else np.zeros(len(cells_k2), bool)
            self.dropped_readings += int((~inside).sum())
            cells_k2, weight_k = cells_k2[inside], weight_k[inside]
            wall_xy_k2 = None if wall_xy_k2 is None else wall_xy_k2[inside]
        local_k2 = cells_k2 - self._origin_ij
        flat_k = local_k2[:, 1] * self._wall_w.shape[1] + local_k2[:, 0]
        if wall_xy_k2 is None:
            self._free_w.reshape(-1)[np.unique(flat_k)] += 1.0
            return
        self._wall_w.reshape(-1)[np.unique(flat_k)] += 1.0
        np.add.at(self._wall_sum_w.reshape(-1), flat_k, weight_k)
        np.add.at(self._wall_xy.reshape(-1, 2), flat_k, wall_xy_k2 * weight_k[:, None])

    # ------------------------------------------------------------------ persistence
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The map as plain arrays (no pickle): the grid as it is and the stored readings."""
        scans = [scan for _, scan in self.scans]
        rows = {name: np.concatenate([getattr(sc, name) for sc in scans]) if scans else np.zeros(0)
                for name in SCAN_ROWS}
        return {
            'floor_z_m': np.array(np.nan if self.floor_z_m is None else self.floor_z_m),
            'ceiling_z_m': np.array(np.nan if self._fused_ceiling_z_m is None else self._fused_ceiling_z_m),
            'ceiling_samples': np.array(self._ceiling_samples, np.float64),
            'origin_ij': self._origin_ij.copy(), 'wall_w': self._wall_w, 'wall_sum_w': self._wall_sum_w,
            'free_w': self._free_w, 'wall_xy': self._wall_xy,
            'stamps_ns': np.array([stamp for stamp, _ in self.scans], np.int64),
            'offsets': np.cumsum([0] + [len(sc.cols_n) for sc in scans]).astype(np.int64),
            'cols': np.concatenate([sc.cols_n for sc in scans]).astype(np.int64) if scans else np.zeros(0, np.int64),
            'spans': np.concatenate([sc.spans_n for sc in scans]) if scans else np.zeros(0, bool),
            'K_n33': np.array([sc.K_33 for sc in scans]).reshape(-1, 3, 3),
            'poses_n44': np.array([sc.world_T_cam for sc in scans]).reshape(-1, 4, 4),
            **{f'rows_{name}': r for name, r in rows.items()}}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Replace the map by one `to_arrays` gave; InputError (the map unchanged) when they do not fit together."""
        try:
            offsets, stamps = arrays['offsets'], arrays['stamps_ns']
            n, m = len(stamps), int(offsets[-1])
            grids = [arrays[k] for k in ('wall_w', 'wall_sum_w', 'free_w')]
            ok = (offsets.shape == (n + 1,) and len(arrays['cols']) == m and len(arrays['spans']) == m
                  and arrays['K_n33'].shape == (n, 3, 3) and arrays['poses_n44'].shape == (n, 4, 4)
                  and all(len(arrays[f'rows_{name}']) == m for name in SCAN_ROWS)
                  and all(g.shape == grids[0].shape and g.ndim == 2 for g in grids)
                  and arrays['wall_xy'].shape == (*grids[0].shape, 2) and arrays['origin_ij'].shape == (2,)
                  and grids[0].size <= self.config.max_cells
                  and np.isfinite(arrays['poses_n44']).all() and np.isfinite(arrays['K_n33']).all())
        except (KeyError, IndexError, TypeError, ValueError) as err:
            raise InputError(f'floor scan arrays are incomplete: {err}') from err
        if not ok:
            raise InputError('floor scan arrays do not fit together (shapes, sizes or non-finite poses)')
        scans = deque(maxlen=int(self.config.max_scans))
        for i in range(n):
            a, b = offsets[i], offsets[i + 1]
            scans.append((int(stamps[i]), Scan(arrays['cols'][a:b], *(arrays[f'rows_{name}'][a:b] for name in SCAN_ROWS),
                                               arrays['spans'][a:b].astype(bool), arrays['K_n33'][i],
                                               arrays['poses_n44'][i])))
        self.reset()
        self.scans = scans
        floor, ceiling = float(arrays['floor_z_m']), float(arrays['ceiling_z_m'])
        self.floor_z_m = floor if np.isfinite(floor) else None
        self._fused_ceiling_z_m = ceiling if np.isfinite(ceiling) else None
        self._ceiling_samples.extend(np.asarray(arrays['ceiling_samples'], np.float64).tolist())
        self._origin_ij = np.asarray(arrays['origin_ij'], np.int64)
        self._wall_w, self._wall_sum_w, self._free_w = (np.array(g, np.float64) for g in grids)
        self._wall_xy = np.array(arrays['wall_xy'], np.float64)

    def _is_wall(self) -> np.ndarray:
        """(ny, nx) bool: the cells that pass the wall test (module docstring)."""
        c = self.config
        wall_w, free_w = self._wall_w, self._free_w
        return (wall_w >= c.min_wall_weight) & (wall_w >= c.min_wall_fraction * (wall_w + free_w))

    def wall_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """(xy_k2 centroids of the wall readings of the wall cells, their wall weight (k,))."""
        is_wall = self._is_wall()
        return self._wall_xy[is_wall] / self._wall_sum_w[is_wall][:, None], self._wall_w[is_wall]

    def has_walls(self) -> bool:
        """Whether some cell passes the wall test (`wall_cells` is not empty)."""
        return bool(self._is_wall().any())

    def wall_points(self) -> np.ndarray:
        """(k * len(wall_heights_m), 3) float64 points in `map`: each wall cell's centroid at the
        configured heights above the floor; (0, 3) while the floor height is unknown."""
        if self.floor_z_m is None:
            return np.zeros((0, 3))
        return self._at_wall_heights(self.wall_cells()[0])

    def visible_wall_points(self, viewpoints_n2: np.ndarray) -> np.ndarray:
        """`wall_points` of the cells that a viewpoint (n, 2) sees unhidden by the wall cells nearer
        to it (`visible_from`)."""
        if self.floor_z_m is None:
            return np.zeros((0, 3))
        xy_k2, _ = self.wall_cells()
        return self._at_wall_heights(xy_k2[visible_from(xy_k2, xy_k2, viewpoints_n2, self.config)])

    def _at_wall_heights(self, xy_k2: np.ndarray) -> np.ndarray:
        heights = np.asarray(self.config.wall_heights_m, np.float64) + self.floor_z_m
        return np.column_stack([np.repeat(xy_k2, len(heights), axis=0), np.tile(heights, len(xy_k2))])


def visible_from(points_n2: np.ndarray, occluders_k2: np.ndarray, viewpoints_v2: np.ndarray,
                 config: FloorScanConfig = FloorScanConfig()) -> np.ndarray:
    """(n,) bool: the points that at least one viewpoint sees, i.e. that lie at most
    `visibility_tolerance_m` beyond the nearest occluder on their bearing from it, within
    max_range_m. Occluders are rasterised at cell_m; a cell occludes when it and its 3x3 block hold
    `visibility_min_neighbours` occupied cells, and it covers every bearing bin its extent spans;
    with doorway_max_m > 0 each viewpoint's doorways are closed first (`close_doorways`).
    Viewpoints farther apart than 0.25 m are used, at most `visibility_viewpoints` of them. With
    no viewpoints every point is kept."""
    seen = _seen_from(points_n2, occluders_k2, viewpoints_v2, config)
    if seen is None:
        return np.ones(len(np.asarray(points_n2).reshape(-1, 2)), bool)
    return seen[1 if config.doorway_max_m > 0 else 0]


def seen_only_through_doorways(points_n2: np.ndarray, viewpoints_v2: np.ndarray,
                               config: FloorScanConfig = FloorScanConfig()) -> np.ndarray:
    """(n,) bool: the points (their own occluders) that some viewpoint sees, but none with its
    doorways closed (`visible_from`): the walls of a hall or of the next room, seen through an open
    door. The test is repeated without the points it found, up to DOORWAY_PASSES times, so that
    what those walls hid (a hall's far walls behind its near ones) goes too. A point hidden from
    every viewpoint, by no wall seen through a doorway, is not one of them (a sensor's cloud holds
    walls behind interior partitions and furniture, which are walls all the same). No point is one
    of them without viewpoints or with doorway_max_m 0."""
    points_n2 = np.asarray(points_n2, np.float64).reshape(-1, 2)
    flagged = np.zeros(len(points_n2), bool)
    if config.doorway_max_m <= 0:
        return flagged
    for _ in range(DOORWAY_PASSES):
        left = np.flatnonzero(~flagged)
        seen = _seen_from(points_n2[left], points_n2[left], viewpoints_v2, config)
        if seen is None or not (found := seen[0] & ~seen[1]).any():
            break
        flagged[left[found]] = True
    return flagged


def _seen_from(points_n2: np.ndarray, occluders_k2: np.ndarray, viewpoints_v2: np.ndarray,
               config: FloorScanConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """((n,) bool seen by some viewpoint, (n,) bool seen by some viewpoint with its doorways
    closed) for `visible_from`; None with no points or no viewpoints."""
    c = config
    points_n2 = np.asarray(points_n2, np.float64).reshape(-1, 2)
    viewpoints_v2 = _spread(np.asarray(viewpoints_v2, np.float64).reshape(-1, 2), 0.25, c.visibility_viewpoints)
    if not len(points_n2) or not len(viewpoints_v2):
        return None
    occluders_k2 = np.asarray(occluders_k2, np.float64).reshape(-1, 2)
    reach = (occluders_k2 >= viewpoints_v2.min(axis=0) - c.max_range_m) \
        & (occluders_k2 <= viewpoints_v2.max(axis=0) + c.max_range_m)
    cells_k2 = _solid_cells(occluders_k2[reach.all(axis=1)], c.cell_m, c.visibility_min_neighbours)
    centres_k2 = (cells_k2 + 0.5) * c.cell_m
    half_m = 0.5 * np.sqrt(2.0) * c.cell_m
    n_bins = int(c.visibility_bearings)
    bin_rad = 2 * np.pi / n_bins
    seen, seen_closed = np.zeros(len(points_n2), bool), np.zeros(len(points_n2), bool)
    for v_2 in viewpoints_v2:
        first = np.full(n_bins, np.inf)
        d_k2 = centres_k2 - v_2
        r_k = np.linalg.norm(d_k2, axis=1)
        near = (r_k > half_m) & (r_k <= c.max_range_m)
        theta_k = np.arctan2(d_k2[near, 1], d_k2[near, 0])
        half_k = np.arcsin(half_m / r_k[near])
        lo_k = np.floor((theta_k - half_k) / bin_rad).astype(np.int64)
        n_k = np.floor((theta_k + half_k) / bin_rad).astype(np.int64) - lo_k + 1
        bins = (np.repeat(lo_k, n_k) + np.arange(n_k.sum()) - np.repeat(np.cumsum(n_k) - n_k, n_k)) % n_bins
        np.minimum.at(first, bins, np.repeat(r_k[near] - half_m, n_k))
        d_n2 = points_n2 - v_2
        r_n = np.linalg.norm(d_n2, axis=1)
        b_n = np.floor(np.arctan2(d_n2[:, 1], d_n2[:, 0]) / bin_rad).astype(np.int64) % n_bins
        in_range_n = r_n <= c.max_range_m
        seen |= in_range_n & (r_n <= first[b_n] + c.visibility_tolerance_m)
        if c.doorway_max_m > 0:
            closed = close_doorways(first, c.doorway_max_m, c.doorway_line_tolerance_m, c.visibility_tolerance_m)
            seen_closed |= in_range_n & (r_n <= closed[b_n] + c.visibility_tolerance_m)
    return seen, seen_closed


DOORWAY_PASSES = 3                   # `seen_only_through_doorways`: a hall's near walls, then what they hid
DOORWAY_SIDE_M = (0.1, 0.2, 0.3)     # the wall must run on in line at these arc lengths beyond each side of a doorway
DOORWAY_REVEAL_M = 0.3               # a doorway's ends may lie this far beyond that line (the jambs' faces)


def close_doorways(first_b: np.ndarray, max_gap_m: float, line_tolerance_m: float, jump_m: float) -> np.ndarray:
    """A viewpoint's nearest-occluder range per bearing bin, (n,) metres (inf: none; bin b spans
    the bearings [b, b + 1) 2 pi / n from the viewpoint), with its doorways closed. A doorway is a
    run of bins between two ends at most max_gap_m apart, where the wall runs on in one line on
    both sides: the profile at DOORWAY_SIDE_M beyond each end lies within line_tolerance_m of a
    line fitted to it, and the ends within DOORWAY_REVEAL_M of that line. At one end at least
    the range jumps out by more than jump_m (or to nothing); at the other it may return to the
    line gradually, as it does where a hall's side wall runs on from the jamb, seen obliquely
    through the door. Its bins get the range of that line. A corner of the room seen across a
    short chord is no doorway: the walls either side of it are not in one line. So what is seen
    only through a door (the far wall of a hall, a room beyond) is hidden, as a wall with a door
    in it hides what is behind it."""
    n = len(first_b)
    if np.isfinite(first_b).sum() < 4:
        return first_b
    theta_b = (np.arange(n) + 0.5) * (2 * np.pi / n)
    # each way round: a jump out at the doorway's first end, its second a jump back or a gradual return
    forward = _close_doorways_from_rising(first_b, theta_b, max_gap_m, line_tolerance_m, jump_m)
    backward = _close_doorways_from_rising(first_b[::-1], theta_b[::-1], max_gap_m, line_tolerance_m, jump_m)
    return np.minimum(forward, backward[::-1])


def _close_doorways_from_rising(first_b: np.ndarray, theta_b: np.ndarray, max_gap_m: float, line_tolerance_m: float,
                                jump_m: float) -> np.ndarray:
    """`close_doorways` for the doorways whose first end, in the order of the bins, jumps out."""
    n = len(first_b)
    finite_b = np.isfinite(first_b)
    bin_rad = 2 * np.pi / n
    unit_b2 = np.column_stack([np.cos(theta_b), np.sin(theta_b)])
    points_b2 = np.where(finite_b[:, None], first_b[:, None] * unit_b2, np.nan)
    rising = np.flatnonzero(finite_b & ~(np.roll(first_b, -1) <= first_b + jump_m))
    falling = np.flatnonzero(finite_b & ~(np.roll(first_b, 1) <= first_b + jump_m))
    out_b = first_b.copy()
    for i in rising:
        # the gap's far end: a falling edge after i within the bearings a gap of max_gap_m spans at
        # this range, the nearest that closes a doorway (a hall's far wall may come first); else
        # where the profile first comes back to the line of the wall before i
        span = int(np.ceil(2 * np.arcsin(min(1.0, max_gap_m / (2 * first_b[i]))) / bin_rad)) + 1
        ahead = np.sort((falling - i) % n)
        for step in ahead[(ahead >= 2) & (ahead <= span)]:
            gap_b = _doorway(i, (i + int(step)) % n, first_b, points_b2, unit_b2, max_gap_m, line_tolerance_m, jump_m)
            if gap_b is not None:
                out_b[(i + np.arange(1, int(step))) % n] = gap_b
                break
        else:
            j = _return_to_line(i, span, first_b, points_b2, line_tolerance_m)
            gap_b = None if j is None else _doorway(i, j, first_b, points_b2, unit_b2, max_gap_m, line_tolerance_m,
                                                    jump_m, gradual=True)
            if gap_b is not None:
                out_b[(i + np.arange(1, (j - i) % n)) % n] = gap_b
    return out_b


def _return_to_line(i: int, span: int, first_b: np.ndarray, points_b2: np.ndarray, line_tolerance_m: float) -> int | None:
    """The first bin from 2 to span bins after i whose profile point lies within line_tolerance_m
    of the line of the wall before i (fitted to i and its points at DOORWAY_SIDE_M before it);
    None where that wall is not straight or nothing comes back."""
    side_k2 = points_b2[_side_bins(i, -1, first_b) + [i]]
    if not np.isfinite(side_k2).all():
        return None
    line = fit_line(side_k2)
    if line.distances_m(side_k2).max() > line_tolerance_m:
        return None
    ahead = (i + np.arange(2, span + 1)) % len(first_b)
    with np.errstate(invalid='ignore'):
        hits = np.flatnonzero(line.distances_m(points_b2[ahead]) <= line_tolerance_m)
    return int(ahead[hits[0]]) if len(hits) else None


def _side_bins(end: int, sign: int, first_b: np.ndarray) -> list[int]:
    """The bins DOORWAY_SIDE_M of arc beyond bin `end` of the profile, on the side `sign` (+1: after it)."""
    bin_rad = 2 * np.pi / len(first_b)
    return [(end + sign * max(1, int(round(side_m / (first_b[end] * bin_rad))))) % len(first_b)
            for side_m in DOORWAY_SIDE_M]


def _doorway(i: int, j: int, first_b: np.ndarray, points_b2: np.ndarray, unit_b2: np.ndarray, max_gap_m: float,
             line_tolerance_m: float, jump_m: float, gradual: bool = False) -> np.ndarray | None:
    """The ranges on the wall's line of the bins between ends i and j of a doorway (`close_doorways`),
    or None where i and j are no doorway's ends. The bins between lie more than jump_m beyond the
    line; with gradual (j a return to the line, `_return_to_line`), beyond it, and some by jump_m."""
    n = len(first_b)
    if not np.linalg.norm(points_b2[j] - points_b2[i]) <= max_gap_m:
        return None
    side_k2 = points_b2[_side_bins(i, -1, first_b) + _side_bins(j, 1, first_b)]
    if not np.isfinite(side_k2).all():
        return None
    line = fit_line(side_k2)        # through both sides
    if not (line.distances_m(side_k2).max() <= line_tolerance_m
            and line.distances_m(points_b2[[i, j]]).max() <= DOORWAY_REVEAL_M):
        return None
    normal_2, offset_m = line.normal_2, line.offset_m
    gap = (i + np.arange(1, int((j - i) % n))) % n
    along_g = unit_b2[gap] @ normal_2
    with np.errstate(divide='ignore', invalid='ignore'):
        on_line_g = np.where(along_g * offset_m > 0, offset_m / along_g, np.inf)
    beyond_g = first_b[gap] > on_line_g + jump_m
    if gradual:
        return on_line_g if beyond_g.any() and np.all(first_b[gap] > on_line_g - line_tolerance_m) else None
    return on_line_g if beyond_g.all() else None


def _spread(points_n2: np.ndarray, spacing_m: float, cap: int) -> np.ndarray:
    """Points at least spacing_m from the ones kept before them, at most `cap` (evenly picked)."""
    kept: list[np.ndarray] = []
    for p in points_n2:
        if not kept or np.min(np.linalg.norm(np.asarray(kept) - p, axis=1)) >= spacing_m:
            kept.append(p)
    out = np.asarray(kept).reshape(-1, 2)
    if len(out) > cap:
        out = out[np.linspace(0, len(out) - 1, cap).round().astype(np.int64)]
    return out


def _solid_cells(xy_k2: np.ndarray, cell_m: float, min_neighbours: int) -> np.ndarray:
    """(m, 2) int cells holding points whose 3x3 block holds at least min_neighbours occupied cells."""
    if not len(xy_k2):
        return np.zeros((0, 2), np.int64)
    cells = np.unique(np.floor(xy_k2 / cell_m).astype(np.int64), axis=0)
    lo = cells.min(axis=0) - 1
    local = cells - lo
    grid = np.zeros((local[:, 1].max() + 2, local[:, 0].max() + 2), np.int32)
    grid[local[:, 1], local[:, 0]] = 1
    padded = np.pad(grid, 1)
    count = sum(padded[1 + dy:1 + dy + grid.shape[0], 1 + dx:1 + dx + grid.shape[1]]
                for dy in (-1, 0, 1) for dx in (-1, 0, 1))
    return cells[count[local[:, 1], local[:, 0]] >= min_neighbours]
