"""The 3D world of an `Apartment` (core/synthetic/apartment.py), ready for ray casting, and a camera
tour that walks through every room of it.

Walls are boxes on their centre lines, split around their doors (a lintel above), windows (wall
below and above) and passages; one floor and one ceiling under the whole footprint; the outdoor
ground and backdrop around it; furniture per room (the rooms' own floor plans place it, clear of
their doors and windows); a ceiling light per room.

The tour (a person walking the flat with a headset or a phone): from the living space it visits
the rooms depth first through the doors and passages, coming back the same way. In each room it
walks to the room's middle and looks around once (yaw 360 degrees, nodding from the floor line up
to the wall tops three times), then walks on through the next door, facing the way it walks and a
little down. A dead end too narrow to look around in (a closet under 1.1 m across) is looked into
from its doorway instead, as a person scanning one would: the camera stands in the door and pans
from one side wall to the other and back, nodding from the floor line up to the wall tops; from
inside, its walls would be nearer than a depth camera sees. Eye height 1.45-1.7 m.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from ..errors import InputError
from .apartment import Apartment
from .furniture import add_furniture, footprint_m2, place_furniture
from .materials import build_texture_pyramid, sample_palette
from .mesh import LABEL_WALL, MeshBuilder
from .rooms import FloorPlan, Opening
from .scene import Lighting, SynthScene, add_floor_and_ceiling, add_outside, raycastable, sample_lighting
from .trajectory import poses_from_angles, wobble

UP_3 = np.array([0.0, 0.0, 1.0])
WALK_SPEED_MPS = (0.8, 1.1)
LOOK_RATE_DEG_S = (60.0, 80.0)
EYE_HEIGHT_M = (1.45, 1.7)
DOOR_APPROACH_M = 0.7            # the tour passes a door straight, from this far before it to this far after
WALK_PITCH_DEG = -8.0
LOOK_NODS = 3                     # nods of a look-around turn
WALL_CLEARANCE_M = 0.4           # a walk around the corner of a room keeps this far from its walls
LOOK_PITCH_SWING_DEG = 22.0      # each from about 30 degrees down (the floor line) to 14 up (the wall tops)
LOOK_IN_CLEARANCE_M = 0.55       # a dead end with no point this far from its walls is looked into from its door
LOOK_IN_HALF_DEG = 95.0          # looking into a room from its door: this far each side of straight in
LOOK_IN_PITCH_DEG = (-5.0, 40.0)  # ... about this pitch, nodding this far each way (walls under a metre away)


class _Look(NamedTuple):
    """How the tour looks where it stands: around once (facing_rad None), or into a room through
    its door, panning LOOK_IN_HALF_DEG each side of facing_rad (the yaw straight in) and back."""
    facing_rad: float | None = None


def room_plans(apartment: Apartment) -> list[FloorPlan]:
    """A FloorPlan per room (its floor polygon, the apartment's height, its doors and windows on the
    polygon edges they lie on; passages count as doors), for placing furniture and lights."""
    plans = []
    for room in apartment.rooms:
        poly = Polygon(room.polygon_n2).simplify(1e-6)
        poly_n2 = np.asarray(shapely.orient_polygons(poly, exterior_cw=False).exterior.coords)[:-1]
        n = len(poly_n2)
        openings = []
        for o in apartment.openings:
            if room.id not in o.rooms:
                continue
            for i in range(n):
                a_2, b_2 = poly_n2[i], poly_n2[(i + 1) % n]
                length = float(np.linalg.norm(b_2 - a_2))
                d_2 = (b_2 - a_2) / length
                n_2 = np.array([-d_2[1], d_2[0]])
                if abs(np.dot(o.midpoint_2 - a_2, n_2)) > 0.15:       # within half a wall of this face
                    continue
                s = sorted([np.dot(o.p0_2 - a_2, d_2), np.dot(o.p1_2 - a_2, d_2)])
                s0, s1 = max(s[0], 0.0), min(s[1], length)
                if s1 - s0 > 0.05:
                    kind = 'window' if o.kind == 'window' else 'door'
                    openings.append(Opening(i, float(s0), float(s1 - s0), float(o.bottom_m),
                                            float(min(o.top_m, apartment.height_m)), kind))
                    break
        plans.append(FloorPlan(poly_n2, apartment.height_m, f'apartment:{room.name}', tuple(openings)))
    return plans


def _add_walls(builder: MeshBuilder, apartment: Apartment, material: int) -> None:
    for w_index, wall in enumerate(apartment.walls):
        d_2 = (wall.end_2 - wall.start_2) / wall.length_m
        along_3, right_3 = np.array([*d_2, 0.0]), np.array([d_2[1], -d_2[0], 0.0])
        start_3 = np.array([*wall.start_2, 0.0]) - 0.5 * wall.thickness_m * (along_3 + right_3)
        length_m = wall.length_m + wall.thickness_m
        holes = []
        for o in apartment.openings:
            if o.wall != w_index:
                continue
            s = sorted([np.dot(o.p0_2 - wall.start_2, d_2), np.dot(o.p1_2 - wall.start_2, d_2)])
            holes.append((s[0] + wall.thickness_m / 2, s[1] + wall.thickness_m / 2, o.bottom_m, o.top_m))
        pieces, s_m, h = [], 0.0, apartment.height_m
        for s0, s1, z0, z1 in sorted(holes):
            pieces += [(s_m, s0, 0.0, h), (s0, s1, 0.0, z0), (s0, s1, z1, h)]
            s_m = s1
        pieces.append((s_m, length_m, 0.0, h))
        for s0, s1, z0, z1 in pieces:
            if s1 - s0 > 1e-6 and z1 - z0 > 1e-6:
                corner_3 = start_3 + s0 * along_3 + z1 * UP_3       # (along, right, down) is right-handed
                builder.add_box(corner_3, (s1 - s0) * along_3, wall.thickness_m * right_3, -(z1 - z0) * UP_3,
                                LABEL_WALL, material)


def build_apartment_scene(apartment: Apartment, rng: np.random.Generator, clutter: bool = True) -> SynthScene:
    """Mesh `apartment` with random materials, a light per room and, with `clutter`, furniture."""
    palette = sample_palette(rng, n_posters=0)
    builder = MeshBuilder(np.array([m.texels_per_m for m in palette.materials]))
    _add_walls(builder, apartment, palette.wall)
    t_ext_m = max(w.thickness_m for w in apartment.walls)
    footprint = Polygon(apartment.outline_n2).buffer(t_ext_m + 0.05, join_style='mitre')
    footprint_n2 = np.asarray(shapely.orient_polygons(footprint, exterior_cw=False).exterior.coords)[:-1]
    outline_plan = FloorPlan(footprint_n2, apartment.height_m, 'apartment')
    add_floor_and_ceiling(builder, outline_plan, palette)
    add_outside(builder, outline_plan, palette, rng.uniform(1.0, 2.0))
    placed = []
    lights = []
    for plan in room_plans(apartment):
        if clutter and plan.area_m2 > 3.0 and not plan.kind.endswith('corridor'):
            placed += place_furniture(plan, rng)
        lights.append(sample_lighting(plan, rng))
    add_furniture(builder, palette, rng, placed)
    lighting = Lighting(lights[0].ambient_3, np.concatenate([li.positions_l3[:1] for li in lights]),
                        np.concatenate([li.colours_l3[:1] for li in lights]), lights[0].falloff_m)
    return raycastable(FloorPlan(apartment.outline_n2, apartment.height_m, 'apartment'), builder.build(),
                       build_texture_pyramid(palette.materials), lighting,
                       tuple(footprint_m2(design, *pose) for design, *pose in placed),
                       tuple(design.height_m for design, *_ in placed))


def _room_graph(apartment: Apartment) -> dict[int, list[tuple[int, object]]]:
    graph: dict[int, list] = {r.id: [] for r in apartment.rooms}
    for o in apartment.openings:
        if o.kind != 'window' and len(o.rooms) == 2:
            a, b = o.rooms
            graph[a].append((b, o))
            graph[b].append((a, o))
    return graph


def _tour_waypoints(apartment: Apartment) -> list[tuple[np.ndarray, _Look | None]]:
    """(point, where to look there or None) of a depth-first walk through the rooms."""
    graph = _room_graph(apartment)
    start = next((r.id for r in apartment.rooms if r.name == 'living'), apartment.rooms[0].id)
    shapes = {r.id: Polygon(r.polygon_n2) for r in apartment.rooms}
    centre = {i: np.asarray(shape.representative_point().coords[0]) for i, shape in shapes.items()}
    for i, shape in shapes.items():     # the middle of the room where it is inside it (L-shaped rooms)
        c = np.asarray(shape.centroid.coords[0])
        if shape.buffer(-0.4).contains(shapely.Point(c)):
            centre[i] = c
    points: list[tuple[np.ndarray, _Look | None]] = [(centre[start], _Look())]
    seen = {start}

    def reach_m(shape: Polygon, point_2: np.ndarray, n_2: np.ndarray) -> float:
        """How far along n_2 from a doorway's middle the tour steps into a room: DOOR_APPROACH_M,
        or less where the room (a shallow closet) ends sooner."""
        return next((m for m in (DOOR_APPROACH_M, 0.5, 0.35)
                     if shape.buffer(-0.15).covers(shapely.Point(point_2 + m * n_2))), 0.25)

    def into(room: int, o) -> np.ndarray:
        """The unit normal of door `o` that points into `room`."""
        d = (o.p1_2 - o.p0_2) / o.width_m
        n = np.array([-d[1], d[0]])
        here = shapes[room]
        return n if here.distance(shapely.Point(o.midpoint_2 + 0.3 * n)) <= here.distance(
            shapely.Point(o.midpoint_2 - 0.3 * n)) else -n

    def go(room: int, o, other: int) -> None:
        """From where the tour stands in `room` through door `o` to the middle of `other`, inside the rooms."""
        n = into(room, o)
        before = o.midpoint_2 + reach_m(shapes[room], o.midpoint_2, n) * n
        after = o.midpoint_2 - reach_m(shapes[other], o.midpoint_2, -n) * n
        points.extend((p, None) for p in _walk(shapes[room], points[-1][0], before))
        points.extend([(o.midpoint_2, None), (after, None)])
        points.extend((p, None) for p in _walk(shapes[other], after, centre[other])[:-1])

    def look_in(room: int, o, other: int) -> None:
        """From `room` to door `o`, look into `other` standing in the door, and step back."""
        n = into(room, o)
        before = o.midpoint_2 + reach_m(shapes[room], o.midpoint_2, n) * n
        points.extend((p, None) for p in _walk(shapes[room], points[-1][0], before))
        points.extend([(o.midpoint_2, _Look(float(np.arctan2(-n[1], -n[0])))), (before, None)])

    def visit(room: int) -> None:
        for other, o in graph[room]:
            if other in seen:
                continue
            seen.add(other)
            if len(graph[other]) == 1 and shapes[other].buffer(-LOOK_IN_CLEARANCE_M).is_empty:
                look_in(room, o, other)
            else:
                go(room, o, other)
                points.append((centre[other], _Look()))
                visit(other)
                go(other, o, room)
            points.append((centre[room], None))
    visit(start)
    if len(seen) < len(apartment.rooms):
        raise InputError(f'rooms {sorted(set(graph) - seen)} cannot be reached through a door: the tour needs '
                         'every room joined to the others')
    return points


def _walk(shape: Polygon, a_2: np.ndarray, b_2: np.ndarray) -> list[np.ndarray]:
    """The points after a_2 up to b_2 of the shortest walk from a_2 to b_2 that keeps WALL_CLEARANCE_M
    off the walls of the room `shape` (through the corners of the room shrunk by that much; an L
    or a room with a closet cut out of it is not crossed straight); straight where none is found."""
    free = shape.buffer(-0.1)

    def clear(p_2, q_2) -> bool:
        return free.covers(LineString([p_2, q_2]))
    if clear(a_2, b_2):
        return [b_2]
    inset = shape.buffer(-WALL_CLEARANCE_M, join_style='mitre')
    nodes = [a_2, b_2] + [np.asarray(c) for g in shapely.get_parts(inset) for c in g.exterior.coords[:-1]]
    dist, prev, done = np.full(len(nodes), np.inf), np.full(len(nodes), -1), np.zeros(len(nodes), bool)
    dist[0] = 0.0
    while True:                          # Dijkstra over the corners that see each other
        u = int(np.argmin(np.where(done, np.inf, dist)))
        if done[u] or not np.isfinite(dist[u]):
            return [b_2]
        if u == 1:
            break
        done[u] = True
        for v in np.flatnonzero(~done):
            step = dist[u] + float(np.linalg.norm(nodes[v] - nodes[u]))
            if step < dist[v] and clear(nodes[u], nodes[v]):
                dist[v], prev[v] = step, u
    path, u = [], 1
    while u != 0:
        path.append(nodes[u])
        u = int(prev[u])
    return path[::-1]


def apartment_tour(apartment: Apartment, rng: np.random.Generator, n_frames: int | None, rate_hz: float
                   ) -> np.ndarray:
    """world_T_cam (n, 4, 4) of the tour. n_frames None: as many as the walk takes at rate_hz;
    else the same tour resampled to n_frames (faster or slower)."""
    speed = float(rng.uniform(*WALK_SPEED_MPS))
    look_rate = np.radians(float(rng.uniform(*LOOK_RATE_DEG_S)))
    eye_m = float(rng.uniform(*EYE_HEIGHT_M))
    keys_t, keys_xy, keys_yaw = [0.0], [], []
    looks = []                                     # (t0, t1, pitch, nod swing) of each look, degrees
    waypoints = _tour_waypoints(apartment)
    yaw = 0.0
    t = 0.0
    keys_xy.append(waypoints[0][0])
    keys_yaw.append(yaw)
    for (p, look), (q, _) in zip(waypoints, waypoints[1:] + [(waypoints[-1][0], None)]):
        if look is not None and look.facing_rad is None:         # look around once where we stand
            looks.append((t, t + 2 * np.pi / look_rate, WALK_PITCH_DEG, LOOK_PITCH_SWING_DEG))
            t += 2 * np.pi / look_rate
            yaw += 2 * np.pi
            keys_t.append(t), keys_xy.append(p), keys_yaw.append(yaw)
        elif look is not None:                     # turn to one side, pan to the other and back
            half = np.radians(LOOK_IN_HALF_DEG)
            turn = (look.facing_rad - half - yaw + np.pi) % (2 * np.pi) - np.pi
            t += abs(turn) / look_rate
            yaw += turn
            keys_t.append(t), keys_xy.append(p), keys_yaw.append(yaw)
            looks.append((t, t + 4 * half / look_rate, *LOOK_IN_PITCH_DEG))
            for sweep in (2 * half, -2 * half):
                t += 2 * half / look_rate
                yaw += sweep
                keys_t.append(t), keys_xy.append(p), keys_yaw.append(yaw)
        step = q - p
        dist = float(np.linalg.norm(step))
        if dist < 1e-6:
            continue
        heading = float(np.arctan2(step[1], step[0]))
        turn = (heading - yaw + np.pi) % (2 * np.pi) - np.pi
        t += abs(turn) / look_rate
        yaw += turn
        keys_t.append(t), keys_xy.append(p), keys_yaw.append(yaw)
        t += dist / speed
        keys_t.append(t), keys_xy.append(q), keys_yaw.append(yaw)
    keys_t = np.asarray(keys_t)
    keys_xy = np.asarray(keys_xy)
    n = int(round(keys_t[-1] * rate_hz)) + 1 if n_frames is None else int(n_frames)
    t_n = np.linspace(0.0, keys_t[-1], n)
    xy_n2 = np.column_stack([np.interp(t_n, keys_t, keys_xy[:, 0]), np.interp(t_n, keys_t, keys_xy[:, 1])])
    yaw_n = np.interp(t_n, keys_t, np.asarray(keys_yaw))
    real_t = t_n * (n - 1) / max(rate_hz * keys_t[-1], 1e-9)       # seconds as streamed
    # Looking around (or in), the camera nods LOOK_NODS times, from the floor line up to the wall
    # tops; walking, it looks ahead and a little down.
    look_deg_n = np.zeros(n)
    for t0, t1, pitch_deg, swing_deg in looks:
        inside = (t_n >= t0) & (t_n <= t1)
        x = (t_n[inside] - t0) / (t1 - t0)
        look_deg_n[inside] = np.sin(np.pi * x) * (pitch_deg - WALK_PITCH_DEG
                                                  + swing_deg * np.sin(2 * np.pi * LOOK_NODS * x))
    pitch_n = np.radians(WALK_PITCH_DEG + 3.0 * wobble(rng, real_t) + look_deg_n)
    roll_n = np.radians(1.5 * wobble(rng, real_t))
    z_n = eye_m + 0.012 * np.sin(2 * np.pi * 1.8 * real_t)
    return poses_from_angles(np.column_stack([xy_n2, z_n]), yaw_n, pitch_n, roll_n)
