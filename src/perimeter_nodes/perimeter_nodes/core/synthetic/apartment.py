"""Random apartments: 4-8 rooms joined by doors and a corridor, in the world `map` frame (z up, metres).

An `Apartment` is the ground truth of the rooms-and-openings stage (core/rooms): every room's
floor polygon (the inner faces of its walls), every wall's centre line and thickness, and every
door, window and open passage with its place along its wall and its heights above the floor.

The layout: a rectangular footprint with a corridor along x; rooms on both sides of the corridor,
each with a door onto it; a living space (open-plan with the kitchen) across the corridor's end,
reached through an open passage (no lintel), with the front door; closets cut out of bedroom
corners with their own door; windows on the exterior walls of the living space, bedrooms and
bathroom. Axis-aligned, then rotated and shifted like `sample_floorplan`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from ..errors import InputError
from .rooms import OFFSET_RANGE_M

APARTMENT_OPENING_KINDS = ('door', 'window', 'opening')
APARTMENT_HEIGHT_RANGE_M = (2.45, 3.0)
INTERIOR_THICKNESS_RANGE_M = (0.10, 0.16)
EXTERIOR_THICKNESS_RANGE_M = (0.16, 0.20)
CORRIDOR_WIDTH_RANGE_M = (1.1, 1.4)
DOOR_WIDTH_RANGE_M = (0.8, 0.95)
CLOSET_DOOR_WIDTH_RANGE_M = (0.6, 0.7)
DOOR_HEAD_RANGE_M = (2.0, 2.1)
WINDOW_WIDTH_RANGE_M = (0.8, 1.6)
WINDOW_SILL_RANGE_M = (0.8, 1.0)
WINDOW_HEAD_RANGE_M = (1.9, 2.15)
JAMB_M = 0.4                     # least wall between an opening and a wall's end or another opening


@dataclass(frozen=True)
class ApartmentRoom:
    """A room: id, name (bedroom, closet, bathroom, corridor, living) and the ccw polygon of its
    floor, bounded by the inner faces of its walls, (n, 2) metres."""

    id: int
    name: str
    polygon_n2: np.ndarray

    @property
    def area_m2(self) -> float:
        return float(Polygon(self.polygon_n2).area)


@dataclass(frozen=True)
class ApartmentWall:
    """A straight wall from floor to ceiling: centre line start_2 -> end_2, thickness, and whether
    it is an exterior wall (seen from inside only)."""

    start_2: np.ndarray
    end_2: np.ndarray
    thickness_m: float
    exterior: bool

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_2 - self.start_2))

    def solid(self) -> Polygon:
        """The wall's footprint: the centre line widened by the thickness, its ends squared off so
        that walls meeting at a corner or a T overlap."""
        return LineString([self.start_2, self.end_2]).buffer(self.thickness_m / 2.0, cap_style='square',
                                                             join_style='mitre')


@dataclass(frozen=True)
class ApartmentOpening:
    """A door (floor to head), window (sill to head) or open passage (floor to ceiling) through wall
    `wall`: p0_2 -> p1_2 on its centre line, bottom_m and top_m above the floor, the rooms it joins."""

    kind: str
    wall: int
    p0_2: np.ndarray
    p1_2: np.ndarray
    bottom_m: float
    top_m: float
    rooms: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.kind not in APARTMENT_OPENING_KINDS:
            raise InputError(f'opening kind {self.kind!r} is unknown: use one of {APARTMENT_OPENING_KINDS}')

    @property
    def width_m(self) -> float:
        return float(np.linalg.norm(self.p1_2 - self.p0_2))

    @property
    def midpoint_2(self) -> np.ndarray:
        return (self.p0_2 + self.p1_2) / 2.0


@dataclass(frozen=True, eq=False)
class Apartment:
    """Rooms, walls and openings of one floor; `outline_n2` is the ccw outer perimeter (the inner
    faces of the exterior walls), which is what the single-room perimeter reports."""

    rooms: tuple[ApartmentRoom, ...]
    walls: tuple[ApartmentWall, ...]
    openings: tuple[ApartmentOpening, ...]
    height_m: float
    outline_n2: np.ndarray
    rotation_rad: float = 0.0


class LayoutBuilder:
    """Collects axis-aligned walls (centre lines), rooms (cells of the centre-line grid) and
    openings, then cuts the room floors out of the cells with the wall solids."""

    def __init__(self, t_interior_m: float, t_exterior_m: float) -> None:
        self.t_interior_m, self.t_exterior_m = t_interior_m, t_exterior_m
        self.walls: list[ApartmentWall] = []
        self.cells: list[tuple[str, Polygon]] = []
        self.openings: list[tuple[str, int, float, float, float, float]] = []   # kind, wall, s0, s1, bottom, top

    def wall(self, a: tuple[float, float], b: tuple[float, float], exterior: bool = False) -> int:
        self.walls.append(ApartmentWall(np.array(a, float), np.array(b, float),
                                        self.t_exterior_m if exterior else self.t_interior_m, exterior))
        return len(self.walls) - 1

    def room(self, name: str, cell: Polygon) -> int:
        self.cells.append((name, cell))
        return len(self.cells) - 1

    def opening(self, kind: str, wall: int, s0_m: float, width_m: float, bottom_m: float, top_m: float) -> None:
        self.openings.append((kind, wall, s0_m, s0_m + width_m, bottom_m, top_m))


def place_span(rng: np.random.Generator, lo_m: float, hi_m: float, width_m: float, jamb_m: float = JAMB_M
           ) -> float | None:
    """Start of a `width_m` span inside [lo_m, hi_m] keeping jamb_m clear at both ends, or None."""
    free_m = hi_m - lo_m - 2 * jamb_m - width_m
    return None if free_m < 0 else lo_m + jamb_m + float(rng.uniform(0.0, free_m))


def _split(rng: np.random.Generator, length_m: float, min_m: float, max_m: float) -> list[float]:
    """Cut [0, length_m] into pieces of min_m..max_m (the last one may be up to max_m + min_m)."""
    cuts, x = [], 0.0
    while length_m - x > max_m + min_m * 0.5:
        x += float(rng.uniform(min_m, max_m))
        cuts.append(x)
    return cuts


def sample_apartment(rng: np.random.Generator, rotate: bool = True) -> Apartment:
    """A random apartment of 4-8 rooms (see the module docstring), every room reachable through
    doors and passages (drawn again until it is); deterministic for an rng state."""
    while True:
        apartment = _draw_apartment(rng, rotate)
        if all_reachable(apartment):
            return apartment


def all_reachable(apartment: Apartment) -> bool:
    """Whether every room can be walked to from the living space through doors and passages."""
    reached = {next(r.id for r in apartment.rooms if r.name == 'living')}
    doors = [set(o.rooms) for o in apartment.openings if o.kind != 'window' and len(o.rooms) == 2]
    grown = True
    while grown:
        more = set().union(*[d for d in doors if d & reached]) if doors else set()
        grown = not more <= reached
        reached |= more
    return len(reached) == len(apartment.rooms)


def _draw_apartment(rng: np.random.Generator, rotate: bool) -> Apartment:
    height_m = float(rng.uniform(*APARTMENT_HEIGHT_RANGE_M))
    b = LayoutBuilder(float(rng.uniform(*INTERIOR_THICKNESS_RANGE_M)), float(rng.uniform(*EXTERIOR_THICKNESS_RANGE_M)))
    while True:
        band_lo_m, band_hi_m = rng.uniform(2.6, 3.8, size=2)
        corridor_m = float(rng.uniform(*CORRIDOR_WIDTH_RANGE_M))
        hall_len_m = float(rng.uniform(4.5, 8.0))
        living_m = float(rng.uniform(3.5, 5.5))
        bottom_cuts = _split(rng, hall_len_m, 2.4, 3.8)
        top_cuts = _split(rng, hall_len_m, 2.4, 3.8)
        n_rooms = 2 + len(bottom_cuts) + len(top_cuts) + 2
        if 4 <= n_rooms <= 7:
            break
    y_c0, y_c1 = band_lo_m, band_lo_m + corridor_m
    depth_m, width_m = y_c1 + band_hi_m, hall_len_m + living_m
    x_l = hall_len_m

    # Exterior walls (ccw), the corridor's two walls, the living space's west wall (open at the corridor).
    south = b.wall((0, 0), (width_m, 0), exterior=True)
    east = b.wall((width_m, 0), (width_m, depth_m), exterior=True)
    north = b.wall((width_m, depth_m), (0, depth_m), exterior=True)
    west = b.wall((0, depth_m), (0, 0), exterior=True)
    corridor_s = b.wall((0, y_c0), (x_l, y_c0))
    corridor_n = b.wall((0, y_c1), (x_l, y_c1))
    b.wall((x_l, 0), (x_l, y_c0))
    b.wall((x_l, y_c1), (x_l, depth_m))
    b.room('corridor', box(0, y_c0, x_l, y_c1))
    b.room('living', box(x_l, 0, width_m, depth_m))
    b.openings.append(('opening', -1, 0.0, 0.0, 0.0, height_m))        # the corridor's open end (placed below)

    def door(wall: int, lo_m: float, hi_m: float, widths: tuple[float, float] = DOOR_WIDTH_RANGE_M) -> None:
        w = float(rng.uniform(*widths))
        s0 = place_span(rng, lo_m, hi_m, w)
        if s0 is not None:
            b.opening('door', wall, s0, w, 0.0, float(rng.uniform(*DOOR_HEAD_RANGE_M)))

    def windows(wall: int, lo_m: float, hi_m: float, n: int, widths=WINDOW_WIDTH_RANGE_M) -> None:
        span = (hi_m - lo_m) / max(n, 1)
        for k in range(n):
            w = float(rng.uniform(*widths))
            s0 = place_span(rng, lo_m + k * span, lo_m + (k + 1) * span, w)
            if s0 is not None:
                b.opening('window', wall, s0, w, float(rng.uniform(*WINDOW_SILL_RANGE_M)),
                          float(min(rng.uniform(*WINDOW_HEAD_RANGE_M), height_m - 0.3)))

    closets_left = 8 - n_rooms
    # Bands of rooms south and north of the corridor; the smallest room of the south band is the bathroom.
    for side, cuts in (('south', bottom_cuts), ('north', top_cuts)):
        xs = [0.0, *cuts, x_l]
        y0, y1 = (0.0, y_c0) if side == 'south' else (y_c1, depth_m)
        widths = np.diff(xs)
        bath = int(np.argmin(widths)) if side == 'south' and len(widths) > 1 else -1
        for k in range(len(widths)):
            xa, xb = xs[k], xs[k + 1]
            if k > 0:
                b.wall((xa, y0), (xa, y1))
            name = 'bathroom' if k == bath else 'bedroom'
            cell = box(xa, y0, xb, y1)
            corridor_wall = corridor_s if side == 'south' else corridor_n
            door_lo, door_hi = xa, xb
            if name == 'bedroom' and xb - xa >= 3.2 and closets_left > 0 and rng.random() < 0.6:
                closets_left -= 1
                # A closet in the bedroom's corner by the corridor, its door facing the bedroom.
                cw = float(rng.uniform(1.4, min(1.8, xb - xa - 1.8)))
                cd = float(rng.uniform(0.7, 1.0))
                at_left = bool(rng.random() < 0.5)
                cx0, cx1 = (xa, xa + cw) if at_left else (xb - cw, xb)
                cy0, cy1 = (y1 - cd, y1) if side == 'south' else (y0, y0 + cd)
                face_y = cy0 if side == 'south' else cy1
                face = b.wall((cx0, face_y), (cx1, face_y))
                side_x = cx1 if at_left else cx0
                b.wall((side_x, cy0), (side_x, cy1))
                b.room('closet', box(cx0, cy0, cx1, cy1))
                cell = cell.difference(box(cx0, cy0, cx1, cy1))
                door(face, 0.0, cw, CLOSET_DOOR_WIDTH_RANGE_M)
                door_lo, door_hi = (cx1, xb) if at_left else (xa, cx0)
            b.room(name, cell)
            # The door onto the corridor: s along the corridor wall, which runs west to east.
            door(corridor_wall, door_lo, door_hi)
            ext_wall = south if side == 'south' else north
            ext_lo = xa if side == 'south' else width_m - xb        # s runs east to west along the north wall
            if name == 'bathroom':
                windows(ext_wall, ext_lo, ext_lo + (xb - xa), 1, (0.5, 0.8))
            else:
                windows(ext_wall, ext_lo, ext_lo + (xb - xa), int(rng.integers(1, 3)))
    # The living space: the front door on the east wall, windows on the south and north walls.
    door(east, 0.0, depth_m)
    windows(south, x_l, width_m, int(rng.integers(1, 3)))
    windows(north, 0.0, living_m, int(rng.integers(1, 3)))
    if rng.random() < 0.5:
        windows(west, 0.0, depth_m - y_c1 - 1.0, 1)                  # the north-west bedroom's side window
    return finish_layout(b, height_m, box(0, 0, width_m, depth_m), rng, rotate, (x_l, y_c0, y_c1))


def finish_layout(b: LayoutBuilder, height_m: float, footprint: Polygon, rng: np.random.Generator, rotate: bool,
                  corridor_end: tuple[float, float, float] | None = None) -> Apartment:
    """The Apartment of a builder's walls, cells and openings: room floors cut out of the cells by
    the wall solids, the outline inside the exterior walls' centre lines (`footprint`), the whole
    rotated (with `rotate`) and shifted. corridor_end: (x, y0, y1) of an open corridor end across
    x = x between y0 and y1, the opening of wall index -1."""
    solids = shapely.union_all([w.solid() for w in b.walls])
    rooms = []
    for name, cell in b.cells:
        floor = cell.difference(solids)
        if floor.geom_type != 'Polygon':
            floor = max(floor.geoms, key=lambda g: g.area)
        rooms.append((name, shapely.orient_polygons(floor.simplify(1e-6), exterior_cw=False)))
    outline = shapely.orient_polygons(footprint.buffer(-b.t_exterior_m / 2.0, join_style='mitre'),
                                      exterior_cw=False)

    rotation_rad = float(rng.uniform(0.0, 2.0 * np.pi)) if rotate else 0.0
    c, s = np.cos(rotation_rad), np.sin(rotation_rad)
    R_22 = np.array([[c, -s], [s, c]])
    centre_2 = np.asarray(footprint.centroid.coords[0])
    offset_2 = rng.uniform(-OFFSET_RANGE_M, OFFSET_RANGE_M, size=2)

    def move(xy_n2) -> np.ndarray:
        return (np.asarray(xy_n2, dtype=np.float64).reshape(-1, 2) - centre_2) @ R_22.T + offset_2

    room_shapes = [shape for _, shape in rooms]

    def rooms_beside(mid_2: np.ndarray, normal_2: np.ndarray, reach_m: float) -> tuple[int, ...]:
        ids = []
        for side in (1.0, -1.0):
            probe = shapely.Point(mid_2 + side * reach_m * normal_2)
            ids += [i for i, shape in enumerate(room_shapes) if shape.distance(probe) < 1e-6]
        return tuple(sorted(set(ids)))

    openings = []
    for kind, w, s0, s1, bottom, top in b.openings:
        if w < 0:            # the corridor's open end: across the corridor at x = x_l, between the wall faces
            x_l, y0, y1 = corridor_end
            a_2, e_2 = np.array([x_l, y0 + b.t_interior_m / 2]), np.array([x_l, y1 - b.t_interior_m / 2])
            normal_2, w_index = np.array([1.0, 0.0]), -1
        else:
            wall = b.walls[w]
            d_2 = (wall.end_2 - wall.start_2) / wall.length_m
            a_2, e_2 = wall.start_2 + s0 * d_2, wall.start_2 + s1 * d_2
            normal_2, w_index = np.array([-d_2[1], d_2[0]]), w
        reach_m = (b.t_exterior_m if w_index >= 0 and b.walls[w_index].exterior else b.t_interior_m) / 2 + 0.05
        joined = rooms_beside((a_2 + e_2) / 2, normal_2, reach_m)
        openings.append(ApartmentOpening(kind, w_index, move(a_2)[0], move(e_2)[0], float(bottom), float(top), joined))
    walls = tuple(ApartmentWall(move(w.start_2)[0], move(w.end_2)[0], w.thickness_m, w.exterior) for w in b.walls)
    out_rooms = tuple(ApartmentRoom(i, name, move(np.asarray(shape.exterior.coords)[:-1]))
                      for i, (name, shape) in enumerate(rooms))
    return Apartment(out_rooms, walls, tuple(openings), height_m, move(np.asarray(outline.exterior.coords)[:-1]),
                     rotation_rad)


@dataclass(frozen=True)
class ApartmentCloud:
    """A sampled wall cloud of an apartment: points_n3 in `map` metres (floor at z = 0)."""

    points_n3: np.ndarray
    apartment: Apartment


def _wall_cut(wall: ApartmentWall, p0_2: np.ndarray, p1_2: np.ndarray) -> Polygon:
    """The part of a wall's solid an opening from p0_2 to p1_2 (on its centre line) removes."""
    return LineString([p0_2, p1_2]).buffer(wall.thickness_m / 2.0 + 0.02, cap_style='flat')


def _furniture_boxes(rng: np.random.Generator, apartment: Apartment, per_room: tuple[int, int]
                     ) -> list[tuple[Polygon, float]]:
    """Boxes (footprint, height 0.5-2.0 m) standing against random walls of the rooms, clear of doors;
    only those lower than a window's sill stand in front of it."""
    doors = shapely.union_all([LineString([o.p0_2, o.p1_2]).buffer(0.9) for o in apartment.openings
                               if o.kind != 'window'] or [Polygon()])
    windows = [(LineString([o.p0_2, o.p1_2]).buffer(0.5), o.bottom_m) for o in apartment.openings if o.kind == 'window']
    boxes = []
    for room in apartment.rooms:
        if room.name in ('corridor', 'closet'):
            continue
        poly = room.polygon_n2
        for _ in range(int(rng.integers(*per_room))):
            i = int(rng.integers(len(poly)))
            a_2, e_2 = poly[i], poly[(i + 1) % len(poly)]
            length_m = float(np.linalg.norm(e_2 - a_2))
            w = float(rng.uniform(0.6, 1.8))
            if length_m < w + 0.4:
                continue
            d_2 = (e_2 - a_2) / length_m
            n_2 = np.array([-d_2[1], d_2[0]])          # into the room (ccw polygon)
            t0 = float(rng.uniform(0.2, length_m - 0.2 - w))
            depth_m = float(rng.uniform(0.35, 0.65))
            corners = [a_2 + t0 * d_2, a_2 + (t0 + w) * d_2, a_2 + (t0 + w) * d_2 + depth_m * n_2,
                       a_2 + t0 * d_2 + depth_m * n_2]
            footprint = Polygon(corners).buffer(0.0)
            height_m = float(rng.uniform(0.5, 2.0))
            if footprint.intersects(doors) or any(footprint.intersects(w) and height_m > sill - 0.05
                                                  for w, sill in windows):
                continue
            boxes.append((footprint, height_m))
    return boxes


def _sample_lines(rng: np.random.Generator, lines, n: int) -> np.ndarray:
    """n points uniform along a (multi)line geometry, (n, 2)."""
    parts = [g for g in getattr(lines, 'geoms', [lines]) if not g.is_empty]
    if not parts or n <= 0:
        return np.zeros((0, 2))
    lengths = np.array([g.length for g in parts])
    which = rng.choice(len(parts), size=n, p=lengths / lengths.sum())
    out = np.zeros((n, 2))
    for k, g in enumerate(parts):
        sel = which == k
        pts = shapely.line_interpolate_point(g, rng.random(int(sel.sum())) * g.length)
        out[sel] = shapely.get_coordinates(pts)
    return out


def sample_apartment_cloud(apartment: Apartment, rng: np.random.Generator, n_points: int = 400_000,
                           noise_m: float = 0.01, clutter: bool = True, outlier_fraction: float = 0.01,
                           levels_fraction: float = 0.0) -> ApartmentCloud:
    """About `n_points` wall points: both faces of interior walls, the inner face of exterior walls,
    the jambs of openings (each opening cut through its wall over its heights), Gaussian noise.

    clutter: furniture boxes against the walls (their faces sampled, the wall behind hidden below
    their tops) and `outlier_fraction` of points scattered through the rooms at random heights.
    levels_fraction: levels_fraction * n_points more on the rooms' floor and ceiling, half each (a
    whole scan rather than a wall cloud).
    """
    if n_points <= 0 or noise_m < 0 or not 0 <= outlier_fraction < 1 or levels_fraction < 0:
        raise InputError(f'give n_points > 0, noise_m >= 0, 0 <= outlier_fraction < 1 and levels_fraction >= 0 '
                         f'(got {n_points}, {noise_m}, {outlier_fraction}, {levels_fraction})')
    walls = apartment.walls
    solid = shapely.union_all([w.solid() for w in walls])
    t_ext_m = max(w.thickness_m for w in walls if w.exterior)
    inside = Polygon(apartment.outline_n2).buffer(t_ext_m - 0.01, join_style='mitre')   # drops outer faces
    h_m = apartment.height_m
    cuts = [(o.bottom_m, o.top_m, _wall_cut(walls[o.wall], o.p0_2, o.p1_2)) for o in apartment.openings
            if o.wall >= 0]
    breaks = sorted({0.0, h_m, *[c[0] for c in cuts], *[c[1] for c in cuts]})
    boxes = _furniture_boxes(rng, apartment, (1, 4)) if clutter else []
    for footprint, top in boxes:
        breaks = sorted({*breaks, min(top, h_m)})

    slabs = []          # (z0, z1, faces linework)
    for z0, z1 in zip(breaks[:-1], breaks[1:]):
        zc = 0.5 * (z0 + z1)
        region = solid.difference(shapely.union_all([c for lo, hi, c in cuts if lo <= zc <= hi] or [Polygon()]))
        faces = region.boundary.intersection(inside)
        covered = [fp.buffer(0.03) for fp, top in boxes if zc < top]
        if covered:
            blocker = shapely.union_all(covered)
            faces = faces.difference(blocker).union(shapely.union_all([fp.boundary for fp in
                                                                       [fp for fp, top in boxes if zc < top]])
                                                    .difference(solid.buffer(0.005)))
        slabs.append((z0, z1, faces))
    area_s = np.array([(z1 - z0) * f.length for z0, z1, f in slabs])
    n_outliers = int(round(outlier_fraction * n_points))
    n_slab = rng.multinomial(n_points - n_outliers, area_s / area_s.sum())
    chunks = []
    for (z0, z1, faces), n in zip(slabs, n_slab):
        xy_n2 = _sample_lines(rng, faces, int(n))
        chunks.append(np.column_stack([xy_n2, rng.uniform(z0, z1, size=len(xy_n2))]))
    floor = shapely.union_all([Polygon(r.polygon_n2) for r in apartment.rooms])

    def on_floor(n: int) -> np.ndarray:
        lo, hi = np.array(floor.bounds[:2]), np.array(floor.bounds[2:])
        xy = rng.uniform(lo, hi, size=(4 * n, 2))
        return xy[shapely.contains_xy(floor, xy[:, 0], xy[:, 1])][:n]

    if n_outliers:
        xy = on_floor(n_outliers)
        chunks.append(np.column_stack([xy, rng.uniform(0.0, h_m, size=len(xy))]))
    n_levels = int(round(levels_fraction * n_points))
    if n_levels:
        xy = on_floor(n_levels)
        chunks.append(np.column_stack([xy, np.where(np.arange(len(xy)) % 2 == 0, 0.0, h_m)]))
    points_n3 = np.vstack(chunks)
    points_n3 = points_n3 + rng.normal(0.0, noise_m, size=points_n3.shape)
    return ApartmentCloud(points_n3[rng.permutation(len(points_n3))], apartment)
