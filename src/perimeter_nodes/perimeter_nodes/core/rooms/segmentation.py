"""Rooms and openings from a wall point cloud (`map`, metres, z up): `find_rooms` (docs/rooms.md).

Walls reach the ceiling; doors, windows and furniture do not. So the room split is drawn from the
wall points in a band just under the wall top (`lintel_band_m`): there the walls are closed over
every door and window (their lintels), and furniture and clutter are absent; in a scan that did
not see a wall's top, from the points that fill enough of its height. Rooms are the connected free
regions of that raster inside the outer walls (and inside the scan's perimeter, where given: it
closes walls a scan saw only in part), after the doorways and passages the raster leaves open
(gaps with nothing below door height between the free ends of two collinear walls) are closed. Each room's outline is then fitted to the points of its walls' inner faces (edges near the
dominant axes snapped to them), and the doors and windows are read from the height profile of the
points along each wall (core/rooms/openings.py).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from ..config import setting
from ..errors import ConfigError, InputError
from .layout import Opening, Room, RoomLayout, RoomWall
from .openings import find_openings, merge_openings, rooms_beside, true_runs

MIN_WALL_TOP_M = 1.5            # a cloud whose walls are lower is refused (wrong up axis or floor)
AXIS_SNAP_DEG = 10.0            # outline edges this close to the dominant directions are snapped to them
MIN_CELL_POINTS = 8             # a wall cell of the lintel band holds about this many points (sets the cell)
MAX_CELL_M = 0.12
MAX_CELLS = 4_000_000           # the raster's size, whatever the cloud's extent
TOP_REACH_M = 1.0               # a cell's wall top: the highest point this close (past furniture at a wall)
BAND_FLOOR_M = 1.2              # where the wall tops were not seen, the walls above this (most furniture is lower)
HEIGHT_BIN_M = 0.25
WALL_HOLE_M = 0.2               # in a scan, a gap along a wall up to this long is a part not seen, not a doorway
TALL_M = 1.25                   # points over this much height are a wall where its top was not seen
UNSEEN_DOOR_HEAD_M = 2.05       # the head of a door whose lintel a scan did not see
MIN_UNSEEN_DOOR_M = 0.4         # a gap with no lintel is reported as a door from this width (a scan's doorways read narrow)
DOOR_WIDE_M = 0.85              # in a scan, a gap narrower than this with no lintel seen is a door (doorways read narrow)
LINTEL_SEEN = 0.2               # a gap with a lintel over this fraction of its length is a door
OPEN_PLAN_M = 1.6               # a gap wider than this across a space from wall to wall: an open plan, no corridor
FACE_BIN_M = 0.025              # bins of the search for a wall face outward of a raster edge
FACE_MIN_PER_M = 100.0          # points a metre of a wall face at least (stray points are far fewer)
FACE_SHARE = 0.25               # the face nearest a room: the first bin with this share of the busiest bin
ONE_FACE_GAP_M = 0.05           # two rooms' outlines closer than this across a wall met on one face of it
ONE_FACE_THICKNESS_M = 0.12     # the thickness of a wall seen from one side only, where no wall gives one
FACE_VIEW_M = 0.2               # a camera this far inside a wall's face (or more) could see it


@dataclass(frozen=True)
class RoomsConfig:
    """Settings of the room split and the opening detection."""

    cell_m: float = setting(0.04, 'raster cell of the room split (m)', (0.01, 0.2), name='rooms_cell_m')
    lintel_band_m: float = setting(0.35, 'the room split reads the wall points this far below the wall top, above '
                                         'doors, windows and furniture (m)', (0.05, 1.5), name='rooms_lintel_band_m')
    max_wall_thickness_m: float = setting(0.25, 'the two faces of a wall are at most this far apart (m)',
                                          (0.05, 0.6), name='rooms_max_wall_thickness_m')
    min_room_m2: float = setting(0.5, 'a free region smaller than this is not a room (m^2)', (0.0, 50.0),
                                 name='rooms_min_room_m2')
    min_room_width_m: float = setting(0.4, 'a free region narrower than this everywhere is not a room (m)',
                                      (0.05, 5.0), name='rooms_min_room_width_m')
    min_jamb_m: float = setting(0.35, 'a doorway or passage is a gap between two walls at least this long (m)',
                                (0.05, 5.0), name='rooms_min_jamb_m')
    passage_width_m: tuple = (0.2, 3.0)       # a scan narrows a doorway by its jambs, and a lintel seen in part
    door_min_height_m: float = setting(1.7, 'a gap from the floor at least this high is a door (m)', (0.5, 3.0),
                                       name='rooms_door_min_height_m')
    door_width_m: tuple = (0.5, 5.5)          # up to a double garage door
    window_min_width_m: float = setting(0.3, 'a window is at least this wide and this high (m)', (0.05, 3.0),
                                        name='rooms_window_min_width_m')
    face_band_m: float = setting(0.05, 'a wall face is fitted to the points this close to it (m)', (0.01, 0.3),
                                 name='rooms_face_band_m')
    scan: bool = setting(False, 'the cloud is a camera scan of wall-labelled points, which may miss the wall tops: '
                                'walls seen over 1.25 m of height count wherever their tops are missing (off: only '
                                'where no wall top is seen within 1 m, as furniture in a cloud is no wall)',
                         name='rooms_scan')

    def __post_init__(self) -> None:
        for name in ('passage_width_m', 'door_width_m'):
            lo, hi = getattr(self, name)
            if not 0 < lo < hi:
                raise ConfigError(f'{name}={getattr(self, name)} must be (lo, hi) with 0 < lo < hi (metres)')
        if self.max_wall_thickness_m < 2 * self.cell_m:
            raise ConfigError(f'max_wall_thickness_m={self.max_wall_thickness_m} must be at least two cells '
                              f'(cell_m={self.cell_m})')


@dataclass(frozen=True)
class _Grid:
    """A raster of the rotated plane uv = R_22 @ xy: cell (row, col) covers v, u from origin_2."""

    origin_2: np.ndarray
    cell_m: float
    shape: tuple[int, int]

    def cells(self, uv_n2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((uv_n2 - self.origin_2) / self.cell_m).astype(np.int64)
        return (np.clip(ij[:, 1], 0, self.shape[0] - 1), np.clip(ij[:, 0], 0, self.shape[1] - 1))

    def count(self, uv_n2: np.ndarray) -> np.ndarray:
        counts = np.zeros(self.shape, dtype=np.int32)
        if len(uv_n2):
            rows, cols = self.cells(uv_n2)
            np.add.at(counts, (rows, cols), 1)
        return counts

    def centre(self, rows, cols) -> np.ndarray:
        """uv (n, 2) of cell centres."""
        return self.origin_2 + (np.column_stack([cols, rows]) + 0.5) * self.cell_m


def _disk(radius_cells: int) -> np.ndarray:
    r = max(int(radius_cells), 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _occupied(counts: np.ndarray) -> np.ndarray:
    """Cells with enough points to be a wall: at least 2, and a tenth of the busiest cells' count."""
    busy = counts[counts > 0]
    if len(busy) == 0:
        return np.zeros(counts.shape, dtype=bool)
    return counts >= max(2.0, 0.1 * float(np.quantile(busy, 0.9)))


def dominant_angle_rad(points_n2: np.ndarray, cell_m: float) -> float:
    """The walls' dominant direction modulo 90 degrees, in [-pi/4, pi/4): the mean of the raster's
    gradient directions weighted by their strength (four-fold, so walls at right angles agree)."""
    lo = points_n2.min(axis=0) - 0.5
    shape = tuple((np.ceil((points_n2.max(axis=0) + 0.5 - lo) / cell_m)).astype(int)[::-1])
    grid = _Grid(lo, cell_m, shape)
    image = np.log1p(grid.count(points_n2).astype(np.float32))
    image = cv2.GaussianBlur(image, (0, 0), 1.5)
    gx, gy = cv2.Sobel(image, cv2.CV_32F, 1, 0), cv2.Sobel(image, cv2.CV_32F, 0, 1)
    phi, w = np.arctan2(gy, gx), np.hypot(gx, gy)
    angle = 0.25 * np.arctan2(float((w * np.sin(4 * phi)).sum()), float((w * np.cos(4 * phi)).sum()))
    return float(angle)


def _rotation(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def _walled_sides(wall: np.ndarray, r: int, c0: int, c1: int, near: int, far: int) -> set[int]:
    """The sides (+1: higher rows, -1: lower) of the wall cells [c0, c1) of row r on which a wall
    runs on across their end: the rows from `near` to `far` away hold wall at those columns. A
    wall's free end has at least one side without."""
    rows, sides = wall.shape[0], set()
    for sign in (1, -1):
        lo, hi = sorted((r + sign * near, r + sign * far))
        lo, hi = max(lo, 0), min(hi + 1, rows)
        if lo >= hi or wall[lo:hi, c0:c1].any():
            sides.add(sign)
    return sides


def _across(wall: np.ndarray, r: int, c: int) -> int:
    """How many wall cells of column c run on without a break through row r (a wall's thickness
    where one runs along the row there)."""
    column = wall[:, c]
    if not column[r]:
        return 0
    up = np.flatnonzero(~column[r:])
    down = np.flatnonzero(~column[:r + 1][::-1])
    return int((up[0] if len(up) else len(column) - r) + (down[0] if len(down) else r + 1) - 1)


def _passages(wall: np.ndarray, below_door: np.ndarray, cell: float, config: RoomsConfig) -> np.ndarray:
    """Cells of the doorways and open passages that the wall raster leaves open (a lintel not seen,
    or none): along rows (and, transposed, columns), a gap of passage width with no points below
    door height between two wall runs of at least min_jamb_m, each somewhere no thicker across the
    row than two walls (a wall along the gap, not one across it), that both end freely, and that
    no row within a wall's thickness closes with points below door height (one face of a wall not
    seen, the other seen whole; a lintel has none below it). Where both
    jambs turn into walls running off to a side, the gap spans a space from wall to wall: a
    corridor's end up to OPEN_PLAN_M wide, beyond that one room's open plan (the arm of an L, a
    kitchen alcove), left open."""
    lo, hi = (int(round(w / cell)) for w in config.passage_width_m)
    min_run = int(round(config.min_jamb_m / cell))
    near = int(np.ceil(config.max_wall_thickness_m / cell)) + 1
    far = near + int(np.ceil(0.3 / cell))
    look = max(2, int(round(0.1 / cell)))
    alcove = int(round(OPEN_PLAN_M / cell))
    thick = int(np.ceil(config.max_wall_thickness_m / cell))
    fill = np.zeros_like(wall)
    for transpose in (False, True):
        w, pts, out = (wall.T, below_door.T, fill.T) if transpose else (wall, below_door, fill)
        for r in range(w.shape[0]):
            runs = true_runs(w[r])
            if len(runs) < 2:
                continue
            for (s0, e0), (s1, e1) in zip(runs[:-1], runs[1:]):
                gap = s1 - e0
                if not (lo <= gap <= hi and e0 - s0 >= min_run and e1 - s1 >= min_run):
                    continue
                inside = pts[r, e0 + 2:s1 - 2] if gap > 4 else pts[r, e0:s1]     # the jambs at its ends aside
                if inside.mean() > 0.1:
                    continue
                if (min(_across(w, r, c) for c in range(s0, e0)) > 2 * near
                        or min(_across(w, r, c) for c in range(s1, e1)) > 2 * near):
                    continue                         # a jamb is a wall across the gap (at a corner), not along it
                left = _walled_sides(w, r, e0 - look, e0, near, far)
                right = _walled_sides(w, r, s1, s1 + look, near, far)
                if len(left) == 2 or len(right) == 2:
                    continue                         # a wall runs on across a jamb: no free end
                if left and right and gap > alcove:
                    continue                         # from wall to wall, wider than a corridor: an open plan
                rows = slice(max(r - thick, 0), r + thick + 1)
                if ((w[rows, e0:s1].mean(axis=1) >= 0.8) & (pts[rows, e0:s1].mean(axis=1) >= 0.5)).any():
                    continue                         # one face of a wall not seen, its other face seen whole
                out[r, e0:s1] = True
    return fill


def _snap_direction(d_2: np.ndarray) -> np.ndarray:
    angle = np.degrees(np.arctan2(d_2[1], d_2[0]))
    nearest = 90.0 * np.round(angle / 90.0)
    if abs(angle - nearest) < AXIS_SNAP_DEG:
        a = np.radians(nearest)
        return np.array([np.cos(a), np.sin(a)])
    return d_2


def _face_offset(dist_n: np.ndarray, length_m: float, reach_m: float, band_m: float) -> float | None:
    """Where the wall face nearest the room lies, outward of a raster edge (m), from the distances
    of the points along `length_m` of it: the first FACE_BIN_M bin of [-band_m, reach_m] that holds
    FACE_SHARE of the busiest one's points (the wall's far face, further out and perhaps seen far
    more, comes after it).
    None where there are fewer than FACE_MIN_PER_M points a metre there (no wall: a passage, with
    stray points at most). The raster's edge lies up to a couple of cells inside the face."""
    window = dist_n[(dist_n > -band_m) & (dist_n < reach_m)]
    if len(window) < max(10.0, FACE_MIN_PER_M * length_m):
        return None
    counts, edges = np.histogram(window, bins=max(int(np.ceil((reach_m + band_m) / FACE_BIN_M)), 1),
                                 range=(-band_m, reach_m))
    first = int(np.argmax(counts >= FACE_SHARE * counts.max()))
    return float(0.5 * (edges[first] + edges[first + 1]))


def _fit_reach_m(cell_m: float, config: RoomsConfig) -> float:
    """How far outward of a raster edge its wall face is looked for (m)."""
    return 2 * cell_m + 2 * config.face_band_m


def _fit_outline(vertices_k2: np.ndarray, face_uv_n2: np.ndarray, cell_m: float, config: RoomsConfig) -> np.ndarray:
    """Move each edge of a ccw raster outline (uv metres) onto the wall face nearest the room
    (`_face_offset`), then onto the median of the wall points within face_band_m of it (twice,
    narrowing), directions near the axes snapped; corners where the fitted lines meet. Edges with
    too few points keep the raster's place."""
    k = len(vertices_k2)
    reach_m = _fit_reach_m(cell_m, config)
    lines = []                 # (point on line, unit direction)
    for i in range(k):
        a_2, b_2 = vertices_k2[i], vertices_k2[(i + 1) % k]
        length = float(np.linalg.norm(b_2 - a_2))
        d_2 = _snap_direction((b_2 - a_2) / max(length, 1e-9))
        n_2 = np.array([d_2[1], -d_2[0]])          # outward of a ccw outline
        mid_2 = (a_2 + b_2) / 2.0
        rel = face_uv_n2 - mid_2
        s, dist = rel @ d_2, rel @ n_2
        half_m = max(length / 2.0 - 0.1, length / 4.0)
        along = np.abs(s) < half_m
        offset = _face_offset(dist[along], 2 * half_m, reach_m, 2 * config.face_band_m)
        if offset is None:
            lines.append((mid_2, d_2))
            continue
        for band in (2 * config.face_band_m, config.face_band_m):
            near = along & (np.abs(dist - offset) < band)
            if near.sum() < 10:
                break
            offset = float(np.median(dist[near]))
        lines.append((mid_2 + offset * n_2, d_2))
    return _corners(lines, vertices_k2)


def _corners(lines: list[tuple[np.ndarray, np.ndarray]], vertices_k2: np.ndarray) -> np.ndarray:
    """The vertices of an outline whose edge i lies on lines[i] (point, unit direction): where
    consecutive lines meet; between two near-parallel ones, vertex i of `vertices_k2` projected
    onto both, averaged."""
    out = []
    for i in range(len(lines)):
        (p, d), (q, e) = lines[i - 1], lines[i]
        cross = d[0] * e[1] - d[1] * e[0]
        if abs(cross) < np.sin(np.radians(20.0)):
            v = vertices_k2[i]
            out.append(0.5 * (p + d * np.dot(v - p, d) + q + e * np.dot(v - q, e)))
        else:
            t = ((q - p)[0] * e[1] - (q - p)[1] * e[0]) / cross
            out.append(p + t * d)
    return np.array(out)


def _facing_edges(outlines: list[np.ndarray], i: int, min_gap_m: float, max_gap_m: float
                  ) -> dict[int, tuple[int, float]]:
    """{edge: (other outline, gap in metres)} of the edges of ccw outline i that another outline faces
    across a wall: the nearest opposite-facing edge min_gap_m < gap <= max_gap_m beyond it (less
    than 0: overlapping) that overlaps half the shorter of the two."""
    outline_k2, out = outlines[i], {}
    for e in range(len(outline_k2)):
        a_2, b_2 = outline_k2[e], outline_k2[(e + 1) % len(outline_k2)]
        length = float(np.linalg.norm(b_2 - a_2))
        d_2 = (b_2 - a_2) / max(length, 1e-9)
        n_2 = np.array([d_2[1], -d_2[0]])             # outward
        for k, q in enumerate(outlines):
            for j in range(len(q) if k != i else 0):
                c_2, e_2 = q[j], q[(j + 1) % len(q)]
                other_m = float(np.linalg.norm(e_2 - c_2))
                if np.dot(d_2, (e_2 - c_2) / max(other_m, 1e-9)) > -0.97:
                    continue
                gap = float(np.dot(c_2 - a_2, n_2))
                s = sorted([np.dot(c_2 - a_2, d_2), np.dot(e_2 - a_2, d_2)])
                if (min_gap_m < gap <= max_gap_m and min(s[1], length) - max(s[0], 0.0) >= 0.5 * min(length, other_m)
                        and (e not in out or gap < out[e][1])):
                    out[e] = (k, gap)
    return out


def _behind_seen_faces(rooms_uv: list[np.ndarray], cameras_uv_n2: np.ndarray, max_thickness_m: float
                       ) -> list[np.ndarray]:
    """The outlines with the walls of rooms no camera entered set back by a wall's thickness where
    no camera saw their inner face.

    A room looked into from its door (a closet) shows the inner faces of its walls but not that of
    the wall the door is in: the camera stands in that wall's plane. The face found there is the
    other room's, and the two outlines meet on it. Such an edge (another room's outline closer than
    ONE_FACE_GAP_M across it, and no camera near the room more than FACE_VIEW_M inside its line)
    moves into the room by the median thickness of the walls between rooms seen from both sides
    (ONE_FACE_THICKNESS_M where none was)."""
    facing = [_facing_edges(rooms_uv, i, -0.05, max_thickness_m + 0.1) for i in range(len(rooms_uv))]
    both_sides = [gap for edges in facing for _, gap in edges.values() if gap > ONE_FACE_GAP_M]
    thickness_m = float(np.median(both_sides)) if both_sides else ONE_FACE_THICKNESS_M
    cameras = shapely.points(cameras_uv_n2)
    out = []
    for i, outline in enumerate(rooms_uv):
        shape = Polygon(outline)
        near = shapely.distance(shape, cameras) < 0.5
        if shapely.contains(shape.buffer(-0.1), cameras).any() or not near.any():
            out.append(outline)                 # entered, or not seen at all
            continue
        lines, moved = [], False
        shared = {e for e, (_, gap) in facing[i].items() if gap <= ONE_FACE_GAP_M}   # the nearest face: the one seen
        for e in range(len(outline)):
            a_2, b_2 = outline[e], outline[(e + 1) % len(outline)]
            d_2 = (b_2 - a_2) / max(float(np.linalg.norm(b_2 - a_2)), 1e-9)
            inward_2 = np.array([-d_2[1], d_2[0]])
            viewed_m = float(np.max((cameras_uv_n2[near] - a_2) @ inward_2))
            shift = e in shared and viewed_m < FACE_VIEW_M
            moved |= shift
            lines.append((a_2 + inward_2 * (thickness_m if shift else 0.0), d_2))
        shifted = _corners(lines, outline) if moved else outline
        out.append(shifted if Polygon(shifted).is_valid and Polygon(shifted).area > 0.5 * shape.area else outline)
    return out


def _outline(mask: np.ndarray, grid: _Grid) -> np.ndarray | None:
    """The ccw outline (uv metres) of the largest region of a bool mask, simplified to 1.5 cells."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    contour = max(contours, key=cv2.contourArea)
    approx = cv2.approxPolyDP(contour, 1.5, True)[:, 0, :].astype(np.float64)
    if len(approx) < 3:
        return None
    uv_k2 = grid.origin_2 + (approx + 0.5) * grid.cell_m
    if Polygon(uv_k2).exterior.is_ccw is False:
        uv_k2 = uv_k2[::-1]
    return uv_k2


def _cell_for(extent_2: np.ndarray) -> float:
    """The smallest cell that keeps a raster of this extent (metres, 1 m margins) to MAX_CELLS."""
    return float(np.sqrt(np.prod(np.asarray(extent_2) + 2.0) / MAX_CELLS))


def _cell_size(wall_uv_n2: np.ndarray, top_m: float, config: RoomsConfig) -> float:
    """The raster cell: config.cell_m, or coarser for a sparse cloud, so that a wall cell of the
    lintel band holds about MIN_CELL_POINTS points (the wall length is read off a 10 cm raster)."""
    _, counts = np.unique(np.floor(wall_uv_n2 / 0.1).astype(np.int64), axis=0, return_counts=True)
    walls = counts >= max(3.0, 0.1 * float(np.quantile(counts, 0.9)))     # not the stray points' cells
    wall_area_m2 = max(walls.sum() * 0.1 * top_m, 1e-6)
    density_per_m2 = counts[walls].sum() / wall_area_m2
    cell = MIN_CELL_POINTS / (density_per_m2 * 0.35)
    return float(np.clip(cell, config.cell_m, MAX_CELL_M))


def _height_extent(grid: _Grid, uv_n2: np.ndarray, z_n: np.ndarray, top_m: float) -> np.ndarray:
    """Cells whose points fill at least TALL_M of height, in HEIGHT_BIN_M bins from 0.3 m up."""
    sel = (z_n > 0.3) & (z_n < top_m)
    n_bins = max(int(np.ceil((top_m - 0.3) / HEIGHT_BIN_M)), 1)
    rows, cols = grid.cells(uv_n2[sel])
    bins = np.clip(((z_n[sel] - 0.3) / HEIGHT_BIN_M).astype(int), 0, n_bins - 1)
    filled = np.zeros((*grid.shape, n_bins), dtype=bool)
    filled[rows, cols, bins] = True
    return filled.sum(axis=2) * HEIGHT_BIN_M >= TALL_M


@dataclass(frozen=True)
class _Rasters:
    """wall: the cells of walls; any_points: cells with wall points at any height; below_door:
    with points below door height; lintel_z: the lowest point above door height (inf: none);
    z_max: the highest point (-inf: none)."""

    wall: np.ndarray
    any_points: np.ndarray
    below_door: np.ndarray
    lintel_z: np.ndarray
    z_max: np.ndarray


def _rasters(grid: _Grid, uv_n2: np.ndarray, z_n: np.ndarray, in_walls: np.ndarray, top_m: float,
             config: RoomsConfig) -> _Rasters:
    """The rasters of a wall cloud in `grid` (uv metres, heights above the floor)."""
    # The wall top near each cell (ceilings differ between rooms): the highest point within
    # TOP_REACH_M, which reaches past furniture standing against a wall; never below BAND_FLOOR_M.
    rows, cols = grid.cells(uv_n2[in_walls])
    z_top = np.full(grid.shape, -np.inf, dtype=np.float32)
    np.maximum.at(z_top, (rows, cols), z_n[in_walls].astype(np.float32))
    z_top = cv2.dilate(z_top, _disk(int(round(TOP_REACH_M / grid.cell_m))))
    band_lo = np.maximum(z_top[rows, cols] - config.lintel_band_m, min(BAND_FLOOR_M, top_m - config.lintel_band_m))
    in_band = np.zeros(len(z_n), dtype=bool)
    in_band[np.flatnonzero(in_walls)] = z_n[in_walls] > band_lo
    any_points = _occupied(grid.count(uv_n2[in_walls]))
    # A wall: points under its top, or, where a scan did not see its top (a camera close to it,
    # looking down), points over at least TALL_M of height (higher than furniture).
    unseen_top = np.ones(grid.shape, bool) if config.scan else z_top < top_m - config.lintel_band_m
    tall = _height_extent(grid, uv_n2, z_n, top_m) & any_points & unseen_top
    wall = _occupied(grid.count(uv_n2[in_band])) | tall
    wall = cv2.morphologyEx(wall.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    if config.scan:     # holes of up to WALL_HOLE_M along the walls' directions: parts a scan did not see
        hole = max(int(round(WALL_HOLE_M / grid.cell_m)), 1) + 2
        wall = (wall | cv2.morphologyEx(wall, cv2.MORPH_CLOSE, np.ones((1, hole), np.uint8))
                | cv2.morphologyEx(wall, cv2.MORPH_CLOSE, np.ones((hole, 1), np.uint8)))
    wall = wall.astype(bool)
    door_z = config.door_min_height_m
    below_door = _occupied(grid.count(uv_n2[(z_n > 0.05) & (z_n < door_z)]))
    over = (z_n > door_z) & in_walls
    lintel_z = np.full(grid.shape, np.inf, dtype=np.float32)
    np.minimum.at(lintel_z, grid.cells(uv_n2[over]), z_n[over])
    lintel_z[~_occupied(grid.count(uv_n2[over]))] = np.inf          # not a stray point
    z_max = np.full(grid.shape, -np.inf, dtype=np.float32)
    np.maximum.at(z_max, grid.cells(uv_n2[in_walls]), z_n[in_walls])
    return _Rasters(wall, any_points, below_door, lintel_z, z_max)


def _passage_openings(passage: np.ndarray, lintel_z: np.ndarray, z_max: np.ndarray, grid: _Grid, top_m: float,
                      config: RoomsConfig) -> list[Opening]:
    """Each closed gap as an opening (uv metres, from end to end of its cells along its long axis,
    at their middle). lintel_z: the lowest point above door height of each cell (inf: none); z_max:
    the highest point of each cell. A lintel over a fifth of the gap or more (a scan sees a lintel
    in parts): a door up to it. No lintel,
    and the walls beside the gap seen well above door height: an open passage. No lintel, but the
    walls beside it not seen that high (a scan that never looked up there), or in a scan a gap
    narrower than DOOR_WIDE_M (whose lintel a scan sees in parts at best): a door, of the usual
    head height UNSEEN_DOOR_HEAD_M, since doors are far more common than passages."""
    n_pass, pass_labels = cv2.connectedComponents(passage.astype(np.uint8), connectivity=8)
    out = []
    for label in range(1, n_pass):
        rows, cols = np.nonzero(pass_labels == label)
        centres = grid.centre(rows, cols)
        along = int(np.ptp(centres[:, 0]) < np.ptp(centres[:, 1]))      # 0: the gap runs along u (columns)
        p0, p1 = np.zeros(2), np.zeros(2)
        p0[along], p1[along] = centres[:, along].min() - grid.cell_m / 2, centres[:, along].max() + grid.cell_m / 2
        p0[1 - along] = p1[1 - along] = float(np.median(centres[:, 1 - along]))
        # Over the gap (not its ends, where the jambs and walls meeting it are), across the wall's thickness.
        span, other = (cols, rows) if along == 0 else (rows, cols)
        trim = int(np.ceil(config.max_wall_thickness_m / grid.cell_m)) if np.ptp(span) > 4 * config.max_wall_thickness_m / grid.cell_m else 1
        inner = (span > span.min() + trim) & (span < span.max() - trim)     # clear of walls meeting the ends
        across = np.clip(other[inner, None] + np.arange(-3, 4), 0, grid.shape[1 - along] - 1)
        heads = (lintel_z[across, span[inner, None]] if along == 0 else lintel_z[span[inner, None], across]).min(axis=1)
        # The jambs: the wall cells just beyond both ends of the gap.
        beyond = np.concatenate([np.arange(span.min() - 4, span.min()), np.arange(span.max() + 1, span.max() + 5)])
        beyond = np.clip(beyond, 0, grid.shape[along] - 1)
        line = int(np.median(other))
        jambs = z_max[line, beyond] if along == 0 else z_max[beyond, line]
        jamb_top = float(np.max(jambs)) if len(jambs) else -np.inf
        if len(heads) and np.isfinite(heads).mean() >= LINTEL_SEEN:
            out.append(Opening('door', p0, p1, 0.0, float(np.median(heads[np.isfinite(heads)]))))
        elif jamb_top > config.door_min_height_m + 0.4 and not (config.scan and np.linalg.norm(p1 - p0) < DOOR_WIDE_M):
            out.append(Opening('opening', p0, p1, 0.0, top_m))
        elif np.linalg.norm(p1 - p0) >= MIN_UNSEEN_DOOR_M:       # narrower: a hole in a wall, closed
            out.append(Opening('door', p0, p1, 0.0, min(UNSEEN_DOOR_HEAD_M, top_m)))
    return out


def _outside(blocked: np.ndarray, cell: float) -> np.ndarray:
    """What the raster's border reaches without crossing a blocked cell or a gap of up to 0.6 m
    between blocked cells (the flood runs on the blocked cells widened by 0.3 m, and is widened
    back by as much up to them)."""
    disk = _disk(int(round(0.3 / cell)))
    widened = cv2.dilate(blocked.astype(np.uint8), disk)
    _, parts = cv2.connectedComponents((widened == 0).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([parts[0], parts[-1], parts[:, 0], parts[:, -1]]))
    flooded = np.isin(parts, border[border > 0])
    return (cv2.dilate(flooded.astype(np.uint8), disk) > 0) & ~blocked


def _split(wall: np.ndarray, barrier: np.ndarray, below_door: np.ndarray, cell: float, config: RoomsConfig,
           viewpoints: np.ndarray | None, outline: np.ndarray | None = None) -> tuple[np.ndarray, int, np.ndarray]:
    """(free-region labels, their count, passage cells) of the raster inside the outer walls.

    Outside is what the raster's border reaches without crossing a `barrier` cell (wall points at
    any height), nor, where the `outline` raster (the scan's perimeter) is given, crossing it: the
    perimeter closes the gaps of walls a scan did not see, so what the walls leave open inside it
    is inside; what the walls enclose stays inside wherever the perimeter runs. Doorways and
    passages close rooms off. One that opens to the outside closes a room only where a camera
    stood inside it (`viewpoints`, a bool raster): a notch between two wings of a building looks
    the same as a room with an open front door. One with the same free region on both sides is
    left open."""
    def outside_of(blocked: np.ndarray) -> np.ndarray:
        reached = _outside(blocked, cell)
        return reached if outline is None else reached & _outside(blocked | outline, cell)

    ring = np.ones((5, 5), np.uint8)
    outside = outside_of(wall | barrier)
    passage = _passages(wall, below_door, cell, config)
    n_pass, pass_labels = cv2.connectedComponents(passage.astype(np.uint8), connectivity=8)
    touching = np.unique(pass_labels[cv2.dilate(outside.astype(np.uint8), ring) > 0])
    exterior = np.isin(pass_labels, touching[touching > 0])
    if viewpoints is not None and exterior.any():
        # Closed by its exterior doorways, a region outside before is a room where a camera stood in it.
        closed_outside = outside_of(wall | barrier | passage)
        n_parts, parts = cv2.connectedComponents((outside & ~closed_outside & ~wall & ~passage).astype(np.uint8),
                                                 connectivity=4)
        entered = np.unique(parts[viewpoints & (parts > 0)])
        outside = closed_outside | (outside & ~np.isin(parts, entered) & ~wall & ~passage)
        touching = np.unique(pass_labels[cv2.dilate(outside.astype(np.uint8), ring) > 0])
        exterior = np.isin(pass_labels, touching[touching > 0])
    passage &= ~exterior
    n_labels, labels = cv2.connectedComponents((~outside & ~wall & ~passage).astype(np.uint8), connectivity=4)
    joining = []
    for label in range(1, n_pass):
        component = pass_labels == label
        if not passage[component].any():
            continue
        beside = np.unique(labels[cv2.dilate(component.astype(np.uint8), ring) > 0])
        if len(beside[beside > 0]) >= 2:
            joining.append(label)
    if len(joining) < n_pass - 1:
        passage &= np.isin(pass_labels, joining)
        n_labels, labels = cv2.connectedComponents((~outside & ~wall & ~passage).astype(np.uint8), connectivity=4)
    return labels, n_labels, passage


def find_rooms(points_n3: np.ndarray, config: RoomsConfig = RoomsConfig(), floor_z_m: float | None = None,
               viewpoints_n2: np.ndarray | None = None, outline_n2: np.ndarray | None = None) -> RoomLayout:
    """Rooms and openings of a wall cloud (n, 3) in `map` (see the module docstring).

    floor_z_m: the floor's height in `map`; None takes the 0.5th percentile of the points' z.
    viewpoints_n2: where the cameras that saw the walls stood (XY, m), when known: a region
    behind a doorway to the outside is a room where a camera stood in it; a room no camera stood
    in was looked into, and its walls shared with a room seen from there are set back by their
    thickness (`_behind_seen_faces`); a room no camera stood in and no door or passage leads into
    is no room one can enter (furniture whose sides were read as walls, a cavity between walls)
    and is left out.
    outline_n2: the scan's perimeter (estimate_perimeter's polygon, (k, 2) XY), when known: it
    closes the walls a scan did not see (see `_split`), so a room seen in part is still a room.
    """
    points_n3 = np.asarray(points_n3, dtype=np.float64)
    if points_n3.ndim != 2 or points_n3.shape[1] != 3:
        raise InputError(f'wall points must have shape (n, 3), got {points_n3.shape}')
    points_n3 = points_n3[np.isfinite(points_n3).all(axis=1)]
    if len(points_n3) < 100:
        raise InputError(f'{len(points_n3)} finite wall points: rooms need a scan of at least 100')
    floor = float(np.quantile(points_n3[:, 2], 0.005)) if floor_z_m is None else float(floor_z_m)
    z_n = points_n3[:, 2] - floor
    top_m = float(np.quantile(z_n, 0.995))
    if top_m < MIN_WALL_TOP_M:
        raise InputError(f'the walls reach {top_m:.2f} m above the floor (z = {floor:.2f}): rooms need walls '
                         f'at least {MIN_WALL_TOP_M} m high; check the up axis and floor_z_m')
    # Far strays would make the raster huge: the extent is that of all but 0.1 % of the points.
    lo_2, hi_2 = np.quantile(points_n3[:, :2], [0.001, 0.999], axis=0)
    near = np.all((points_n3[:, :2] >= lo_2 - 1.0) & (points_n3[:, :2] <= hi_2 + 1.0), axis=1)
    points_n3, z_n = points_n3[near], z_n[near]
    R_22 = _rotation(-dominant_angle_rad(points_n3[:, :2], max(config.cell_m, _cell_for(hi_2 - lo_2))))
    uv_n2 = points_n3[:, :2] @ R_22.T
    in_walls = (z_n > 0.05) & (z_n < top_m + 0.1)
    cell = max(_cell_size(uv_n2[in_walls], top_m, config), _cell_for(np.ptp(uv_n2, axis=0)))
    lo = uv_n2.min(axis=0) - 1.0
    grid = _Grid(lo, cell, tuple(np.ceil((uv_n2.max(axis=0) + 1.0 - lo) / cell).astype(int)[::-1]))

    rasters = _rasters(grid, uv_n2, z_n, in_walls, top_m, config)
    viewpoints, cameras_uv = None, None
    if viewpoints_n2 is not None and len(viewpoints_n2):
        cameras_uv = np.asarray(viewpoints_n2, dtype=np.float64)[:, :2] @ R_22.T
        viewpoints = np.zeros(grid.shape, dtype=bool)
        viewpoints[grid.cells(cameras_uv)] = True
    outline = None
    if outline_n2 is not None and len(outline_n2) >= 3:
        rows, cols = grid.cells(np.asarray(outline_n2, dtype=np.float64)[:, :2] @ R_22.T)
        outline = np.zeros(grid.shape, np.uint8)
        cv2.polylines(outline, [np.stack([cols, rows], axis=1).astype(np.int32)], True, 1)
        outline = outline > 0
    labels, n_labels, passage = _split(rasters.wall, rasters.any_points, rasters.below_door, cell, config,
                                       viewpoints, outline)

    # Rooms: free regions wide and large enough, their outlines fitted to the wall faces.
    distance = cv2.distanceTransform((labels > 0).astype(np.uint8), cv2.DIST_L2, 5)
    face_uv = uv_n2[(z_n > 0.1) & in_walls]
    rooms_uv, room_labels = [], np.zeros_like(labels)
    for label in range(1, n_labels):
        mask = labels == label
        if mask.sum() * cell * cell < config.min_room_m2 or distance[mask].max() < config.min_room_width_m / 2 / cell:
            continue
        # A wall cell or two that stray points left against a wall would notch the outline.
        smooth = (cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0)
        outline = _outline(smooth & ((labels == 0) | mask), grid)
        if outline is None:
            continue
        fitted = _fit_outline(outline, face_uv, cell, config)
        shape_fit = Polygon(fitted)
        if not shape_fit.is_valid or shape_fit.hausdorff_distance(Polygon(outline)) > _fit_reach_m(cell, config) * 1.5:
            fitted = outline                     # the fit went astray: keep the raster's outline
        rooms_uv.append(fitted)
        room_labels[mask] = len(rooms_uv)
    if cameras_uv is not None and rooms_uv:
        rooms_uv = _behind_seen_faces(rooms_uv, cameras_uv, config.max_wall_thickness_m)

    openings_uv = find_openings(rooms_uv, uv_n2, z_n, top_m, config)
    openings_uv += _passage_openings(passage, rasters.lintel_z, rasters.z_max, grid, top_m, config)
    R_back = R_22.T
    openings = []
    for o in merge_openings(openings_uv):
        beside = rooms_beside(o, room_labels, grid.cells, config.max_wall_thickness_m)
        if beside:
            openings.append(Opening(o.kind, o.p0_2 @ R_back.T, o.p1_2 @ R_back.T, o.bottom_m, o.top_m, beside))
    if cameras_uv is not None:
        rooms_uv, openings = _enterable(rooms_uv, openings, room_labels, viewpoints)
    rooms = [Room(i, outline @ R_back.T) for i, outline in enumerate(rooms_uv)]
    rooms = [Room(r.id, r.polygon_n2, _room_walls(i, rooms, config.max_wall_thickness_m)) for i, r in enumerate(rooms)]
    return RoomLayout(tuple(rooms), tuple(openings), top_m)


def _enterable(rooms_uv: list[np.ndarray], openings: list[Opening], room_labels: np.ndarray,
               viewpoints: np.ndarray) -> tuple[list[np.ndarray], list[Opening]]:
    """The rooms (outlines, their ids their indices) a camera stood in or a door or passage leads
    into, and the openings beside them with the room ids renumbered (see find_rooms)."""
    entered = set(int(label) - 1 for label in np.unique(room_labels[viewpoints & (room_labels > 0)]))
    entered |= {i for o in openings if o.kind != 'window' for i in o.rooms}
    new_id = {old: new for new, old in enumerate(i for i in range(len(rooms_uv)) if i in entered)}
    kept_openings = []
    for o in openings:
        rooms = tuple(new_id[i] for i in o.rooms if i in new_id)
        if rooms:
            kept_openings.append(dataclasses.replace(o, rooms=rooms))
    return [rooms_uv[i] for i in sorted(new_id)], kept_openings


def _room_walls(i: int, rooms: list[Room], max_thickness_m: float) -> tuple[RoomWall, ...]:
    """Each edge of room i as a wall, with the room across it (`_facing_edges`: at most
    max_thickness_m + 0.1 m away) and the wall's thickness."""
    poly = rooms[i].polygon_n2
    across = _facing_edges([r.polygon_n2 for r in rooms], i, 0.0, max_thickness_m + 0.1)
    return tuple(RoomWall(poly[e], poly[(e + 1) % len(poly)], *((rooms[across[e][0]].id, across[e][1])
                                                                if e in across else (None, None)))
                 for e in range(len(poly)))
