"""Random houses: 10-17 rooms on one floor, a second family of layouts beside the apartments.

Where an apartment (apartment.py) is a corridor with rooms on its two sides, a house is a
rectangular or L-shaped footprint cut at random (a binary space partition) into rooms of any
arrangement:
- a garage at one end, with a single or a double garage door (2.4-5 m wide, under a lintel);
- an open-plan living space: the living room with the kitchen and dining areas merged into it,
  often L-shaped, with the front door;
- halls (long strips of 1.0-1.4 m), bedrooms (some with a walk-in closet cut out of a corner),
  bathrooms, a laundry room (by the garage where one touches it), small rooms and closets.

Doors join the rooms along a random spanning tree rooted at the living space; closets, bathrooms
and the garage are dead ends, so a bathroom may be reached only through a bedroom (en suite);
a few more doors close loops; between the living space and a hall there is sometimes an open
passage (no lintel) instead of a door; doors may stand 0.15 m from a corner. Windows on the
exterior walls (small and high in bathrooms). Walls 10-20 cm thick.

The result is an `Apartment` (the one ground truth type of a floor), so the wall clouds, the
scene and the tour of apartment.py and apartment_scene.py take it unchanged.
"""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import box

from .apartment import (CLOSET_DOOR_WIDTH_RANGE_M, DOOR_HEAD_RANGE_M, DOOR_WIDTH_RANGE_M, EXTERIOR_THICKNESS_RANGE_M,
                        INTERIOR_THICKNESS_RANGE_M, WINDOW_HEAD_RANGE_M, WINDOW_SILL_RANGE_M, WINDOW_WIDTH_RANGE_M,
                        Apartment, LayoutBuilder, all_reachable, finish_layout, place_span)

HOUSE_HEIGHT_RANGE_M = (2.4, 2.8)
HOUSE_WIDTH_RANGE_M = (13.0, 19.0)
HOUSE_DEPTH_RANGE_M = (8.5, 12.0)
HOUSE_ROOMS = (10, 17)
GARAGE_WIDTH_RANGE_M = (3.4, 6.4)
GARAGE_DEPTH_RANGE_M = (5.8, 7.0)
DOUBLE_GARAGE_M = 5.6                        # a garage at least this wide may have a double door
GARAGE_DOOR_WIDTHS_M = ((2.4, 2.8), (4.3, 5.0))   # single, double
GARAGE_DOOR_HEAD_RANGE_M = (2.1, 2.25)
FRONT_DOOR_WIDTH_RANGE_M = (0.9, 1.05)
HALL_WIDTH_RANGE_M = (1.0, 1.4)
PASSAGE_WIDTH_RANGE_M = (1.0, 2.4)
MIN_CELL_M = 1.7                             # the least side of a room cut by the partition
HOUSE_JAMB_M = 0.15                          # least wall beside a door (the apartments keep 0.4 m)
OPENING_GAP_M = 0.3                          # least wall between two openings of one wall
DEAD_ENDS = ('closet', 'bathroom', 'garage')


def sample_house(rng: np.random.Generator, rotate: bool = True) -> Apartment:
    """A random house of 10-17 rooms (see the module docstring), every room reachable through
    doors and passages; deterministic for an rng state."""
    while True:
        house = _draw_house(rng, rotate)
        if house is not None and HOUSE_ROOMS[0] <= len(house.rooms) <= HOUSE_ROOMS[1] and all_reachable(house):
            return house


def _partition(rng: np.random.Generator, rect: tuple[float, float, float, float], leaves: list) -> None:
    """Cut rect (x0, y0, x1, y1) into ('room' | 'hall', rect) leaves: across its longer side at a
    random place, or (a fifth of the time) a hall strip along it, until the pieces are room-sized."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    long_m, short_m = max(w, h), min(w, h)
    if long_m < 2 * MIN_CELL_M or (long_m <= 5.5 and w * h <= 20.0 and (w * h < 10.0 or rng.random() < 0.5)):
        leaves.append(('room', rect))
        return
    along_x = w >= h
    hall_m = float(rng.uniform(*HALL_WIDTH_RANGE_M))
    if short_m >= 2 * MIN_CELL_M + hall_m and 5.0 <= long_m <= 11.0 and rng.random() < 0.2:
        lo, hi = (y0, y1) if along_x else (x0, x1)
        c0 = float(rng.uniform(lo + MIN_CELL_M, hi - MIN_CELL_M - hall_m))
        c1 = c0 + hall_m
        if along_x:
            parts = [(x0, y0, x1, c0), (x0, c1, x1, y1)]
            leaves.append(('hall', (x0, c0, x1, c1)))
        else:
            parts = [(x0, y0, c0, y1), (c1, y0, x1, y1)]
            leaves.append(('hall', (c0, y0, c1, y1)))
    else:
        lo, hi = (x0, x1) if along_x else (y0, y1)
        c = float(rng.uniform(lo + MIN_CELL_M, hi - MIN_CELL_M))
        parts = [(x0, y0, c, y1), (c, y0, x1, y1)] if along_x else [(x0, y0, x1, c), (x0, c, x1, y1)]
    for part in parts:
        _partition(rng, part, leaves)


def _segments(lines) -> list[tuple[np.ndarray, np.ndarray]]:
    """The straight pieces (longer than 5 cm) of the linework in a shapely geometry."""
    parts = [g for g in shapely.get_parts(lines) if g.geom_type in ('LineString', 'LinearRing')]
    if not parts:
        return []
    out = []
    for line in shapely.get_parts(shapely.line_merge(shapely.union_all(parts))):
        coords = np.asarray(line.simplify(1e-6).coords)
        out += [(a, b) for a, b in zip(coords[:-1], coords[1:]) if np.linalg.norm(b - a) > 0.05]
    return out


def _draw_house(rng: np.random.Generator, rotate: bool) -> Apartment | None:
    height_m = float(rng.uniform(*HOUSE_HEIGHT_RANGE_M))
    b = LayoutBuilder(float(rng.uniform(*INTERIOR_THICKNESS_RANGE_M)), float(rng.uniform(*EXTERIOR_THICKNESS_RANGE_M)))
    width_m, depth_m = float(rng.uniform(*HOUSE_WIDTH_RANGE_M)), float(rng.uniform(*HOUSE_DEPTH_RANGE_M))
    garage_w = float(rng.uniform(*GARAGE_WIDTH_RANGE_M))
    garage_d = min(float(rng.uniform(*GARAGE_DEPTH_RANGE_M)), depth_m)
    if depth_m - garage_d < 2.2:
        garage_d = depth_m
    rects = [(0.0, garage_d, garage_w, depth_m)] if garage_d < depth_m else []
    if rng.random() < 0.45:                  # an L: the far corner of the footprint cut away
        cut_w = float(rng.uniform(0.3, 0.45)) * (width_m - garage_w)
        cut_d = float(rng.uniform(0.3, 0.45)) * depth_m
        rects += [(garage_w, 0.0, width_m - cut_w, depth_m), (width_m - cut_w, 0.0, width_m, depth_m - cut_d)]
    else:
        rects.append((garage_w, 0.0, width_m, depth_m))
    leaves: list = []
    for rect in rects:
        _partition(rng, rect, leaves)
    garage = box(0.0, 0.0, garage_w, garage_d)
    footprint = shapely.union_all([garage, *[box(*r) for _, r in leaves]]).simplify(1e-6)
    cells = [(kind, box(*r)) for kind, r in leaves]

    # The open-plan living space: the largest room cell on the outside, with one or two neighbours.
    outside = footprint.boundary
    rooms_idx = [i for i, (kind, _) in enumerate(cells) if kind == 'room']
    if len(rooms_idx) < 4:
        return None
    living = max((i for i in rooms_idx if cells[i][1].boundary.intersection(outside).length > 1.0),
                 key=lambda i: cells[i][1].area, default=None)
    if living is None:
        return None
    merged, shape = {living}, cells[living][1]
    for _ in range(int(rng.choice([0, 1, 2], p=[0.1, 0.6, 0.3]))):
        near = [i for i in rooms_idx if i not in merged and cells[i][1].area >= 6.0
                and shape.boundary.intersection(cells[i][1].boundary).length >= 1.0
                and shape.area + cells[i][1].area <= 60.0]
        if not near:
            break
        pick = near[int(rng.integers(len(near)))]
        merged.add(pick)
        shape = shape.union(cells[pick][1]).simplify(1e-6)
    rooms: list[list] = [['living', shape, None], ['garage', garage, None]]     # name, polygon, closet's bedroom

    rest = sorted((i for i in rooms_idx if i not in merged), key=lambda i: cells[i][1].area)
    named: dict[int, str] = {}
    by_garage = [i for i in rest if cells[i][1].area <= 9.0 and cells[i][1].distance(garage) < 1e-6]
    if by_garage or rng.random() < 0.8:
        named[(by_garage or rest)[0]] = 'laundry'
    for i in rest:
        if i in named:
            continue
        area = cells[i][1].area
        if area < 3.5:
            named[i] = 'closet'
        elif area <= 8.0 and sum(n == 'bathroom' for n in named.values()) < 3:
            named[i] = 'bathroom'
        else:
            named[i] = 'bedroom'
    rooms += [['corridor', cell, None] for kind, cell in cells if kind == 'hall']
    for i in rest:
        rooms.append([named[i], cells[i][1], None])
    # Walk-in closets in the corners of some bedrooms.
    for k in range(len(rooms)):
        name, cell, _ = rooms[k]
        x0, y0, x1, y1 = cell.bounds
        if name != 'bedroom' or min(x1 - x0, y1 - y0) < 3.0 or len(rooms) >= HOUSE_ROOMS[1] or rng.random() > 0.5:
            continue
        cw = float(rng.uniform(1.2, min(2.0, max(x1 - x0, y1 - y0) - 1.8)))
        cd = float(rng.uniform(0.8, 1.2))
        sx, sy = (cw, cd) if rng.random() < 0.5 else (cd, cw)
        cx = x0 if rng.random() < 0.5 else x1 - sx
        cy = y0 if rng.random() < 0.5 else y1 - sy
        closet = box(cx, cy, cx + sx, cy + sy)
        rooms[k][1] = cell.difference(closet)
        rooms.append(['closet', closet, k])

    # Walls: the boundary shared by each pair of rooms, and each room's part of the outline.
    between: dict[tuple[int, int], list[tuple[int, float]]] = {}
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            if rooms[i][1].distance(rooms[j][1]) > 1e-6:
                continue
            for a_2, e_2 in _segments(rooms[i][1].boundary.intersection(rooms[j][1].boundary)):
                wall = b.wall(tuple(a_2), tuple(e_2))
                between.setdefault((i, j), []).append((wall, float(np.linalg.norm(e_2 - a_2))))
    exterior: dict[int, list[tuple[int, float]]] = {}
    for i, (_, shape_i, _) in enumerate(rooms):
        for a_2, e_2 in _segments(shape_i.boundary.intersection(outside)):
            exterior.setdefault(i, []).append((b.wall(tuple(a_2), tuple(e_2), exterior=True),
                                               float(np.linalg.norm(e_2 - a_2))))
    used: dict[int, list[tuple[float, float]]] = {}

    def put(kind: str, wall: int, length_m: float, width_m: float, bottom_m: float, top_m: float,
            jamb_m: float = HOUSE_JAMB_M) -> bool:
        for _ in range(8):
            s0 = place_span(rng, 0.0, length_m, width_m, jamb_m)
            if s0 is None:
                return False
            if all(s0 + width_m + OPENING_GAP_M <= u0 or s0 >= u1 + OPENING_GAP_M for u0, u1 in used.get(wall, [])):
                used.setdefault(wall, []).append((s0, s0 + width_m))
                b.opening(kind, wall, s0, width_m, bottom_m, top_m)
                return True
        return False

    def door(i: int, j: int) -> bool:
        """A door (or an open passage) on the longest wall between rooms i and j."""
        wall, length_m = max(between[(min(i, j), max(i, j))], key=lambda wl: wl[1])
        names = {rooms[i][0], rooms[j][0]}
        if names == {'living', 'corridor'} and length_m >= 2.0 and rng.random() < 0.5:
            w = float(rng.uniform(PASSAGE_WIDTH_RANGE_M[0],
                                  min(PASSAGE_WIDTH_RANGE_M[1], length_m - 2 * HOUSE_JAMB_M)))
            return put('opening', wall, length_m, w, 0.0, height_m)
        w = float(rng.uniform(*(CLOSET_DOOR_WIDTH_RANGE_M if 'closet' in names else DOOR_WIDTH_RANGE_M)))
        return put('door', wall, length_m, w, 0.0, float(rng.uniform(*DOOR_HEAD_RANGE_M)))

    def may_join(frm: int, to: int) -> bool:
        if rooms[frm][0] in DEAD_ENDS and not (rooms[frm][0] == 'garage' and rooms[to][0] == 'laundry'):
            return False
        return rooms[to][2] is None or rooms[to][2] == frm          # a walk-in closet opens into its bedroom

    reached, joined = {0}, set()
    while len(reached) < len(rooms):
        options = [(frm, to) for i, j in between for frm, to in ((i, j), (j, i))
                   if frm in reached and to not in reached and may_join(frm, to)]
        if not options:
            return None
        weights = np.array([4.0 if rooms[frm][0] in ('living', 'corridor') or rooms[to][0] == 'garage' and
                            rooms[frm][0] == 'laundry' else 1.0 for frm, to in options])
        frm, to = options[int(rng.choice(len(options), p=weights / weights.sum()))]
        if not door(frm, to):
            return None
        reached.add(to)
        joined.add((min(frm, to), max(frm, to)))
    for i, j in between:                     # a few loops: a second door between rooms that are not dead ends
        if (i, j) not in joined and rng.random() < 0.1 and may_join(i, j) and may_join(j, i):
            door(i, j)

    def longest_outside(i: int) -> tuple[int, float] | None:
        return max(exterior.get(i, []), key=lambda wl: wl[1], default=None)

    wall_len = longest_outside(1)
    if wall_len is None:
        return None
    double = wall_len[1] >= DOUBLE_GARAGE_M and garage_w >= DOUBLE_GARAGE_M and rng.random() < 0.6
    if not put('door', *wall_len, float(rng.uniform(*GARAGE_DOOR_WIDTHS_M[int(double)])), 0.0,
               float(rng.uniform(*GARAGE_DOOR_HEAD_RANGE_M)), jamb_m=0.3):
        return None
    front = longest_outside(0)
    if front is None or not put('door', *front, float(rng.uniform(*FRONT_DOOR_WIDTH_RANGE_M)), 0.0,
                                float(rng.uniform(*DOOR_HEAD_RANGE_M))):
        return None
    laundry = next((i for i, r in enumerate(rooms) if r[0] == 'laundry'), None)
    if laundry is not None and longest_outside(laundry) is not None and rng.random() < 0.4:
        put('door', *longest_outside(laundry), float(rng.uniform(*DOOR_WIDTH_RANGE_M)), 0.0,
            float(rng.uniform(*DOOR_HEAD_RANGE_M)))
    for i, (name, _, _) in enumerate(rooms):
        for wall, length_m in exterior.get(i, []):
            if name in ('bedroom', 'living'):
                n = int(rng.integers(1, 3 if name == 'bedroom' else 4))
            elif name in ('bathroom', 'laundry', 'garage'):
                n = int(rng.random() < {'bathroom': 0.7, 'laundry': 0.5, 'garage': 0.4}[name])
            else:
                n = 0
            for _ in range(min(n, int(length_m // 1.6))):
                if name == 'bathroom':
                    put('window', wall, length_m, float(rng.uniform(0.5, 0.8)), float(rng.uniform(1.1, 1.4)),
                        float(min(rng.uniform(1.8, 2.0), height_m - 0.3)), jamb_m=0.3)
                else:
                    put('window', wall, length_m, float(rng.uniform(*WINDOW_WIDTH_RANGE_M)),
                        float(rng.uniform(*WINDOW_SILL_RANGE_M)),
                        float(min(rng.uniform(*WINDOW_HEAD_RANGE_M), height_m - 0.3)), jamb_m=0.3)
    for name, shape_i, _ in rooms:
        b.room(name, shape_i)
    return finish_layout(b, height_m, footprint, rng, rotate)
