"""The rooms and openings of a scanned floor, in `map` (metres, z up, heights above the floor).

A `RoomLayout` is what `find_rooms` returns and what perimeter.json's "rooms" and "openings" hold:
each room a closed counter-clockwise polygon of its floor (bounded by the inner faces of its walls),
each opening a door, window or open passage on a wall, with the rooms it joins.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

OPENING_KINDS = ('door', 'window', 'opening')


@dataclass(frozen=True)
class RoomWall:
    """An edge of a room polygon (vertex i -> i+1): the wall's inner face. `room` is the room on
    its other side (None: an exterior wall, or nothing seen beyond), `thickness_m` the distance to
    that room's face (None where unknown)."""

    p0_2: np.ndarray
    p1_2: np.ndarray
    room: int | None = None
    thickness_m: float | None = None

    def to_json(self) -> dict:
        return {'p0': _xy(self.p0_2), 'p1': _xy(self.p1_2), 'room': self.room,
                'thickness_m': None if self.thickness_m is None else round(float(self.thickness_m), 3)}


@dataclass(frozen=True)
class Room:
    """A room: `id` (stable across updates of a live stream), its ccw floor polygon (n, 2), walls."""

    id: int
    polygon_n2: np.ndarray
    walls: tuple[RoomWall, ...] = ()

    @property
    def area_m2(self) -> float:
        return float(Polygon(self.polygon_n2).area)

    def to_json(self) -> dict:
        return {'id': int(self.id), 'polygon': [_xy(p) for p in self.polygon_n2],
                'area_m2': round(self.area_m2, 3), 'walls': [w.to_json() for w in self.walls]}


@dataclass(frozen=True)
class Opening:
    """A door (from the floor up to `top_m`), a window (from its sill `bottom_m` to its head `top_m`)
    or an open passage (floor to ceiling) through a wall: p0_2 -> p1_2 across it in `map`, the ids of
    the rooms it joins (one for an opening to the outside)."""

    kind: str
    p0_2: np.ndarray
    p1_2: np.ndarray
    bottom_m: float
    top_m: float
    rooms: tuple[int, ...] = ()

    @property
    def width_m(self) -> float:
        return float(np.linalg.norm(np.asarray(self.p1_2) - np.asarray(self.p0_2)))

    @property
    def midpoint_2(self) -> np.ndarray:
        return (np.asarray(self.p0_2) + np.asarray(self.p1_2)) / 2.0

    def to_json(self) -> dict:
        return {'kind': self.kind, 'p0': _xy(self.p0_2), 'p1': _xy(self.p1_2),
                'bottom_m': round(float(self.bottom_m), 3), 'top_m': round(float(self.top_m), 3),
                'width_m': round(self.width_m, 3), 'rooms': [int(r) for r in self.rooms]}


@dataclass(frozen=True)
class WallSegment:
    """A straight wall: p0_2 -> p1_2 is its face in room rooms[0], which lies on the face's left;
    the wall is `thickness_m` thick to the right of it."""

    p0_2: np.ndarray
    p1_2: np.ndarray
    thickness_m: float
    rooms: tuple[int, ...]

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.p1_2 - self.p0_2))

    def distance_m(self, point_2: np.ndarray) -> float:
        """Distance from a point to the wall's middle plane (between its faces), within its length."""
        d_2 = (self.p1_2 - self.p0_2) / max(self.length_m, 1e-9)
        right_2 = np.array([d_2[1], -d_2[0]])
        rel = np.asarray(point_2) - self.p0_2
        along = float(np.clip(rel @ d_2, 0.0, self.length_m))
        return float(np.hypot(rel @ d_2 - along, rel @ right_2 - self.thickness_m / 2))


@dataclass(frozen=True)
class RoomLayout:
    """Rooms and openings of one scan; `wall_top_m` is the height of the walls above the floor."""

    rooms: tuple[Room, ...] = ()
    openings: tuple[Opening, ...] = ()
    wall_top_m: float = 0.0

    def to_json(self) -> dict:
        return {'wall_height_m': round(float(self.wall_top_m), 3), 'rooms': [r.to_json() for r in self.rooms],
                'openings': [o.to_json() for o in self.openings]}

    def wall_segments(self, exterior_thickness_m: float) -> list[WallSegment]:
        """Each wall once: a wall between two rooms (from the lower id's side) with its measured
        thickness, and every other room edge as an exterior wall of `exterior_thickness_m`."""
        out = []
        for room in self.rooms:
            for wall in room.walls:
                if wall.room is not None and wall.room < room.id:
                    continue                     # drawn from the other room's side
                shared = wall.room is not None and wall.thickness_m is not None
                out.append(WallSegment(np.asarray(wall.p0_2, float), np.asarray(wall.p1_2, float),
                                       float(wall.thickness_m) if shared else exterior_thickness_m,
                                       (room.id, wall.room) if shared else (room.id,)))
        return out

    @classmethod
    def from_json(cls, doc: dict) -> 'RoomLayout':
        rooms = tuple(Room(int(r['id']), np.asarray(r['polygon'], dtype=np.float64),
                           tuple(RoomWall(np.asarray(w['p0'], float), np.asarray(w['p1'], float), w.get('room'),
                                          w.get('thickness_m')) for w in r.get('walls', [])))
                      for r in doc.get('rooms', []))
        openings = tuple(Opening(o['kind'], np.asarray(o['p0'], float), np.asarray(o['p1'], float),
                                 float(o['bottom_m']), float(o['top_m']), tuple(int(i) for i in o.get('rooms', [])))
                         for o in doc.get('openings', []))
        return cls(rooms, openings, float(doc.get('wall_height_m', 0.0)))


def _xy(p_2) -> list[float]:
    return [round(float(p_2[0]), 4), round(float(p_2[1]), 4)]
