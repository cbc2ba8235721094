"""Random floor plans of single rooms in the world `map` frame (z up, metres).

A `FloorPlan` is the ground truth of the whole pipeline: the closed counter-clockwise polygon of the
room's exterior walls, its height, the door and window openings cut into those walls, and the
interior partition walls (e.g. between two joined rooms).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from ..errors import InputError

# Kinds that sample_floorplan(kind=None) draws from; fixed, so that every seed keeps its room.
RANDOM_FLOORPLAN_KINDS = ('rectangle', 'L', 'T', 'U', 'angled45', 'free', 'two_rooms')
# Every kind; those after the random ones are drawn only when named ('chain': 10-16 walls; 'small':
# a closet, bathroom or laundry room).
FLOORPLAN_KINDS = (*RANDOM_FLOORPLAN_KINDS, 'chain', 'small')
OPENING_KINDS = ('door', 'window')

HEIGHT_RANGE_M = (2.3, 3.2)
RECTANGLE_SIDE_RANGE_M = (3.0, 8.0)
SMALL_SIDE_RANGE_M = (1.4, 3.0)     # 'small': a closet, bathroom or laundry room, a box this size a side
OFFSET_RANGE_M = 3.0            # the room is shifted by up to this much in x and y
MIN_EDGE_M = 0.8                # no exterior wall is shorter
MIN_ANGLE_DEG = 60.0            # no interior angle is sharper
COLLINEAR_TOL_DEG = 8.0         # consecutive edges turn by at least this much
OPENING_MARGIN_M = 0.3          # free wall between an opening and a corner or another opening
DOOR_HEIGHT_RANGE_M = (2.0, 2.15)
INTERIOR_WALL_DOOR_WIDTH_RANGE_M = (1.35, 1.6)   # wide enough to walk through 0.5 m from the jambs


@dataclass(frozen=True)
class Opening:
    """A door or window cut through exterior wall `edge_index` (edge i runs vertex i -> i+1).

    The hole spans [start_m, start_m + width_m] along the edge, measured from vertex i, and
    [z_bottom_m, z_top_m] in height above the floor (z = 0 in `map`).
    """

    edge_index: int
    start_m: float
    width_m: float
    z_bottom_m: float
    z_top_m: float
    kind: str

    def __post_init__(self) -> None:
        if self.kind not in OPENING_KINDS:
            raise InputError(f'opening kind {self.kind!r} is unknown: use one of {OPENING_KINDS}')
        if self.width_m <= 0 or self.z_top_m <= self.z_bottom_m or self.start_m < 0:
            raise InputError(f'opening {self} is empty or starts before its edge: '
                             'give start_m >= 0, width_m > 0 and z_top_m > z_bottom_m')


@dataclass(frozen=True, eq=False)
class FloorPlan:
    """A room in `map`.

    polygon_n2: float64 (n, 2) exterior wall polygon (inner wall faces), counter-clockwise, metres,
        first vertex not repeated, simple, no collinear vertices.
    height_m: floor (z = 0) to ceiling distance.
    kind: one of FLOORPLAN_KINDS.
    openings: doors and windows in the exterior walls.
    interior_walls_k22: float64 (k, 2, 2) centre-line segments [start_xy, end_xy] of the interior
        partition walls; a doorway in a partition shows up as a gap between two segments.
    rotation_rad: the rotation of the room about z applied after it was drawn axis-aligned.
    The arrays are stored read-only; plans compare by identity (they hold arrays).
    """

    polygon_n2: np.ndarray
    height_m: float
    kind: str
    openings: tuple[Opening, ...] = ()
    interior_walls_k22: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    rotation_rad: float = 0.0

    def __post_init__(self) -> None:
        polygon_n2 = np.array(self.polygon_n2, dtype=np.float64)
        walls_k22 = np.array(self.interior_walls_k22, dtype=np.float64).reshape(-1, 2, 2)
        if polygon_n2.ndim != 2 or polygon_n2.shape[0] < 3 or polygon_n2.shape[1] != 2:
            raise InputError(f'floor plan polygon has shape {polygon_n2.shape}: give (n >= 3, 2) vertices')
        if polygon_signed_area_m2(polygon_n2) <= 0:
            raise InputError('floor plan polygon is clockwise or degenerate: give counter-clockwise vertices')
        bad = [o for o in self.openings if not 0 <= o.edge_index < len(polygon_n2)]
        if bad:
            raise InputError(f'openings {bad} name edges outside 0..{len(polygon_n2) - 1}')
        polygon_n2.flags.writeable = False
        walls_k22.flags.writeable = False
        object.__setattr__(self, 'polygon_n2', polygon_n2)
        object.__setattr__(self, 'interior_walls_k22', walls_k22)

    @property
    def edge_lengths_n(self) -> np.ndarray:
        """Length in metres of each exterior edge i (vertex i -> i+1)."""
        return np.linalg.norm(np.roll(self.polygon_n2, -1, axis=0) - self.polygon_n2, axis=1)

    @property
    def area_m2(self) -> float:
        return polygon_signed_area_m2(self.polygon_n2)


def polygon_signed_area_m2(polygon_n2: np.ndarray) -> float:
    """Shoelace area of an (n, 2) polygon: positive when counter-clockwise."""
    x, y = polygon_n2[:, 0], polygon_n2[:, 1]
    return float(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def interior_angles_deg(polygon_n2: np.ndarray) -> np.ndarray:
    """Interior angle in degrees at each vertex of a counter-clockwise (n, 2) polygon (0..360)."""
    incoming_n2 = polygon_n2 - np.roll(polygon_n2, 1, axis=0)
    outgoing_n2 = np.roll(polygon_n2, -1, axis=0) - polygon_n2
    turn_rad = np.arctan2(incoming_n2[:, 0] * outgoing_n2[:, 1] - incoming_n2[:, 1] * outgoing_n2[:, 0],
                          np.sum(incoming_n2 * outgoing_n2, axis=1))
    return 180.0 - np.degrees(turn_rad)


def sample_floorplan(rng: np.random.Generator, kind: str | None = None, rotate: bool = True) -> FloorPlan:
    """Draw a random room of `kind` (one of FLOORPLAN_KINDS), about 3-9 m across (chains up to 12 m,
    'small' rooms 1.4-3 m).

    kind None draws one of RANDOM_FLOORPLAN_KINDS (the original seven kinds, not 'chain'), with the
    same draws as before 'chain' existed, so a seed gives the same room as it always did.
    The room is drawn axis-aligned, then rotated by a uniform angle in [0, 2 pi) about the origin when
    `rotate`, then shifted by up to OFFSET_RANGE_M in x and y. Deterministic for a given `rng` state.
    """
    if kind is None:
        kind = RANDOM_FLOORPLAN_KINDS[int(rng.integers(len(RANDOM_FLOORPLAN_KINDS)))]
    if kind not in _SHAPE_SAMPLERS:
        raise InputError(f'floor plan kind {kind!r} is unknown: use one of {FLOORPLAN_KINDS} (or None for random)')
    polygon_n2, interior_walls_k22 = _SHAPE_SAMPLERS[kind](rng)
    polygon_n2 = _clean_polygon(polygon_n2)
    height_m = float(rng.uniform(*HEIGHT_RANGE_M))
    openings = _sample_openings(rng, polygon_n2, height_m, interior_walls_k22)

    rotation_rad = float(rng.uniform(0.0, 2.0 * np.pi)) if rotate else 0.0
    c, s = np.cos(rotation_rad), np.sin(rotation_rad)
    R_22 = np.array([[c, -s], [s, c]])
    centre_2 = polygon_n2.mean(axis=0)
    offset_2 = rng.uniform(-OFFSET_RANGE_M, OFFSET_RANGE_M, size=2)
    polygon_n2 = (polygon_n2 - centre_2) @ R_22.T + offset_2
    interior_walls_k22 = (interior_walls_k22 - centre_2) @ R_22.T + offset_2
    return FloorPlan(polygon_n2, height_m, kind, openings, interior_walls_k22, rotation_rad)


def _clean_polygon(polygon_n2: np.ndarray) -> np.ndarray:
    """Counter-clockwise copy of a simple polygon with collinear and repeated vertices removed."""
    ring = shapely.orient_polygons(Polygon(polygon_n2).simplify(1e-9), exterior_cw=False)
    return np.asarray(ring.exterior.coords, dtype=np.float64)[:-1]


def _no_walls() -> np.ndarray:
    return np.zeros((0, 2, 2))


def _rectangle(rng: np.random.Generator, side_range_m: tuple[float, float] = RECTANGLE_SIDE_RANGE_M
               ) -> tuple[np.ndarray, np.ndarray]:
    w, d = rng.uniform(*side_range_m, size=2)
    return np.array([[0, 0], [w, 0], [w, d], [0, d]], dtype=np.float64), _no_walls()


def _l_shape(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Outer w x d rectangle with an a x b notch taken out of its +x +y corner."""
    w, d = rng.uniform(4.0, 9.0, size=2)
    a = rng.uniform(1.5, w - 2.0)
    b = rng.uniform(1.5, d - 2.0)
    return np.array([[0, 0], [w, 0], [w, d - b], [w - a, d - b], [w - a, d], [0, d]], dtype=np.float64), _no_walls()


def _t_shape(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A w-wide bar of depth t on top of an s-wide stem starting at x0."""
    w = rng.uniform(5.0, 9.0)
    d = rng.uniform(4.0, 8.0)
    t = rng.uniform(1.8, d - 1.8)
    s = rng.uniform(1.8, w - 2.4)
    x0 = rng.uniform(1.2, w - s - 1.2)
    return np.array([[x0, 0], [x0 + s, 0], [x0 + s, d - t], [w, d - t], [w, d], [0, d], [0, d - t], [x0, d - t]],
                    dtype=np.float64), _no_walls()


def _u_shape(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Outer w x d rectangle with a notch of depth n between arms of width l and r."""
    w = rng.uniform(5.6, 9.0)
    d = rng.uniform(4.0, 8.0)
    l, r = rng.uniform(1.8, (w - 1.6) / 2.0, size=2)
    n = rng.uniform(1.2, d - 1.8)
    return np.array([[0, 0], [w, 0], [w, d], [w - r, d], [w - r, d - n], [l, d - n], [l, d], [0, d]],
                    dtype=np.float64), _no_walls()


def _angled45(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A rectangle or L with one or two convex corners cut by 45 degree walls of at least 1 m."""
    base_n2, _ = (_rectangle if rng.random() < 0.5 else _l_shape)(rng)
    lengths_n = np.linalg.norm(np.roll(base_n2, -1, axis=0) - base_n2, axis=1)
    convex = np.flatnonzero(interior_angles_deg(base_n2) < 180.0)
    n_cuts = int(rng.integers(1, 3))
    min_cut_m = 1.0 / np.sqrt(2.0)     # the diagonal wall is >= 1 m
    cuts_m = {}
    for i in rng.permutation(convex):
        # Both neighbouring edges keep >= MIN_EDGE_M even if their other end is cut as well.
        max_cut_m = min(lengths_n[i - 1], lengths_n[i]) / 2.0 - MIN_EDGE_M / 2.0
        if max_cut_m > min_cut_m and len(cuts_m) < n_cuts:
            cuts_m[int(i)] = rng.uniform(min_cut_m, min(max_cut_m, 2.0))
    n = len(base_n2)
    out = []
    for i in range(n):
        if i not in cuts_m:
            out.append(base_n2[i])
            continue
        to_prev = base_n2[i - 1] - base_n2[i]
        to_next = base_n2[(i + 1) % n] - base_n2[i]
        out.append(base_n2[i] + cuts_m[i] * to_prev / np.linalg.norm(to_prev))
        out.append(base_n2[i] + cuts_m[i] * to_next / np.linalg.norm(to_next))
    return np.array(out), _no_walls()


def _free(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A star-shaped polygon of 5-8 vertices at free angles, rejection-sampled until it is well-formed."""
    while True:
        n = int(rng.integers(5, 9))
        angles_rad = (np.arange(n) + rng.uniform(-0.3, 0.3, size=n)) * (2.0 * np.pi / n)
        radii_m = rng.uniform(1.8, 4.2, size=n)
        polygon_n2 = np.stack([radii_m * np.cos(angles_rad), radii_m * np.sin(angles_rad)], axis=1)
        if _well_formed(polygon_n2):
            return polygon_n2, _no_walls()


def _two_rooms(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Room A [0, wa] x [0, da] joined on its +x wall to room B [wa, wa + wb] x [yb, yb + db] by a doorway."""
    wa, da, wb, db = rng.uniform(3.0, 6.0, size=4)
    overlap_min_m = INTERIOR_WALL_DOOR_WIDTH_RANGE_M[1] + 2 * OPENING_MARGIN_M + 0.4
    yb = rng.uniform(overlap_min_m - db, da - overlap_min_m)
    if abs(yb) < MIN_EDGE_M:            # snap near-flush walls so that no exterior edge is tiny
        yb = 0.0
    if abs(yb + db - da) < MIN_EDGE_M:
        db = da - yb
    union = box(0.0, 0.0, wa, da).union(box(wa, yb, wa + wb, yb + db))
    shared_lo_m, shared_hi_m = max(0.0, yb), min(da, yb + db)
    door_width_m = rng.uniform(*INTERIOR_WALL_DOOR_WIDTH_RANGE_M)
    door_lo_m = rng.uniform(shared_lo_m + OPENING_MARGIN_M, shared_hi_m - OPENING_MARGIN_M - door_width_m)
    walls_k22 = np.array([[[wa, shared_lo_m], [wa, door_lo_m]],
                          [[wa, door_lo_m + door_width_m], [wa, shared_hi_m]]])
    return np.asarray(union.exterior.coords)[:-1], walls_k22


CHAIN_CORNERS = (10, 16)          # corners of a 'chain' room
CHAIN_MAX_DIAGONAL_M = 12.5       # bounding-box diagonal of a 'chain' room
CHAIN_OVERLAP_M = 1.5             # consecutive bays share at least this much wall


def _chain(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A suite of 3-4 axis-aligned bays (boxes 1.6-3.2 m wide, 2-5 m deep) side by side along x,
    each shifted in y against the previous one by a random jog (consecutive bays overlap by at
    least CHAIN_OVERLAP_M; a jog under MIN_EDGE_M is snapped flush), their union rejection-sampled
    until it has CHAIN_CORNERS corners, is well-formed and fits CHAIN_MAX_DIAGONAL_M."""
    while True:
        n_bays = int(rng.integers(3, 5))
        widths_k = rng.uniform(1.6, 3.2, size=n_bays)
        depths_k = rng.uniform(2.0, 5.0, size=n_bays)
        y0_k = np.zeros(n_bays)
        for k in range(1, n_bays):
            y0_k[k] = y0_k[k - 1] + rng.uniform(CHAIN_OVERLAP_M - depths_k[k], depths_k[k - 1] - CHAIN_OVERLAP_M)
            if abs(y0_k[k] - y0_k[k - 1]) < MIN_EDGE_M:              # flush floors
                y0_k[k] = y0_k[k - 1]
            top_jog_m = y0_k[k] + depths_k[k] - (y0_k[k - 1] + depths_k[k - 1])
            if abs(top_jog_m) < MIN_EDGE_M:                          # flush tops
                depths_k[k] -= top_jog_m
        x0_k = np.concatenate([[0.0], np.cumsum(widths_k)[:-1]])
        union = shapely.union_all([box(x, y, x + w, y + d) for x, y, w, d in zip(x0_k, y0_k, widths_k, depths_k)])
        if union.geom_type != 'Polygon' or len(union.interiors) > 0:
            continue
        polygon_n2 = _clean_polygon(np.asarray(union.exterior.coords)[:-1])
        extent_2 = polygon_n2.max(axis=0) - polygon_n2.min(axis=0)
        if (CHAIN_CORNERS[0] <= len(polygon_n2) <= CHAIN_CORNERS[1] and _well_formed(polygon_n2)
                and np.linalg.norm(extent_2) <= CHAIN_MAX_DIAGONAL_M):
            return polygon_n2, _no_walls()


_SHAPE_SAMPLERS = {'rectangle': _rectangle, 'L': _l_shape, 'T': _t_shape, 'U': _u_shape,
                   'angled45': _angled45, 'free': _free, 'two_rooms': _two_rooms, 'chain': _chain,
                   'small': partial(_rectangle, side_range_m=SMALL_SIDE_RANGE_M)}


def _well_formed(polygon_n2: np.ndarray) -> bool:
    """Simple, counter-clockwise, edges >= MIN_EDGE_M, angles >= MIN_ANGLE_DEG, none near 180 degrees."""
    if not Polygon(polygon_n2).is_valid or polygon_signed_area_m2(polygon_n2) <= 0:
        return False
    angles_deg = interior_angles_deg(polygon_n2)
    lengths_n = np.linalg.norm(np.roll(polygon_n2, -1, axis=0) - polygon_n2, axis=1)
    return bool(lengths_n.min() >= MIN_EDGE_M and angles_deg.min() >= MIN_ANGLE_DEG
                and angles_deg.max() <= 360.0 - MIN_ANGLE_DEG
                and np.abs(angles_deg - 180.0).min() >= COLLINEAR_TOL_DEG)


def _sample_openings(rng: np.random.Generator, polygon_n2: np.ndarray, height_m: float,
                     interior_walls_k22: np.ndarray) -> tuple[Opening, ...]:
    """Zero to two doors and up to three windows on random exterior edges, none overlapping.

    Doors avoid walls that touch an interior partition so that the partition never meets a doorway.
    """
    lengths_n = np.linalg.norm(np.roll(polygon_n2, -1, axis=0) - polygon_n2, axis=1)
    touches_partition = _edges_touching(polygon_n2, interior_walls_k22)
    taken: dict[int, list[tuple[float, float]]] = {i: [] for i in range(len(polygon_n2))}
    openings = []
    wishes = ['door'] * int(rng.integers(0, 3)) + ['window'] * int(rng.integers(0, 4))
    for kind in wishes:
        if kind == 'door':
            width_m = rng.uniform(0.8, 1.0)
            z_bottom_m, z_top_m = 0.0, rng.uniform(*DOOR_HEIGHT_RANGE_M)
        else:
            width_m = rng.uniform(0.8, 1.8)
            z_bottom_m = rng.uniform(0.8, 1.0)
            z_top_m = min(rng.uniform(1.8, 2.2), height_m - 0.25)
        edge = int(rng.integers(len(polygon_n2)))
        free_m = lengths_n[edge] - 2 * OPENING_MARGIN_M - width_m
        if free_m <= 0 or (kind == 'door' and touches_partition[edge]):
            continue
        start_m = OPENING_MARGIN_M + rng.uniform(0.0, free_m)
        span = (start_m - OPENING_MARGIN_M, start_m + width_m + OPENING_MARGIN_M)
        if any(span[0] < hi and lo < span[1] for lo, hi in taken[edge]):
            continue
        taken[edge].append((start_m, start_m + width_m))
        openings.append(Opening(edge, float(start_m), float(width_m), float(z_bottom_m), float(z_top_m), kind))
    return tuple(openings)


def _edges_touching(polygon_n2: np.ndarray, segments_k22: np.ndarray) -> np.ndarray:
    """(n,) bool: exterior edge i has an endpoint of one of the segments within 1 cm of it."""
    touching_n = np.zeros(len(polygon_n2), dtype=bool)
    endpoints_m2 = segments_k22.reshape(-1, 2)
    for i in range(len(polygon_n2)):
        edge = shapely.LineString([polygon_n2[i], polygon_n2[(i + 1) % len(polygon_n2)]])
        touching_n[i] = any(edge.distance(shapely.Point(p)) < 0.01 for p in endpoints_m2)
    return touching_n
