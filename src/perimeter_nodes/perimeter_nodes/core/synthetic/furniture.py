"""Furniture made of boxes, placed against walls and free-standing without cutting the walkable space.

A piece is drawn in its local frame: x along its width, y from its back (against the wall) into the
room, z up from the floor; all in metres. Labels: furniture is LABEL_OTHER.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiLineString, Polygon, box

from .freespace import WALL_CLEARANCE_M, free_space_parts
from .materials import Palette
from .mesh import LABEL_OTHER, MeshBuilder
from .rooms import FloorPlan

DOOR_KEEP_OUT_M = 1.2          # nothing stands this close in front of a door or in a doorway
WALL_GAP_RANGE_M = (0.02, 0.08)
MIN_FREE_FRACTION = 0.45       # furniture leaves at least this share of the empty room's walkable area
NECK_MARGIN_M = 0.15           # ... and no walkable neck narrower than twice this
TALL_M, TALL_MAX_WALL_SHARE = 1.2, 0.5   # a piece taller than TALL_M hides at most half of its wall


@dataclass(frozen=True)
class Part:
    """A box [x0, x1] x [y0, y1] x [z0, z1] in the piece's frame; `role` picks the palette material;
    `front_role`, when set, covers the +y face with that material (book spines on a shelf)."""

    x0: float
    y0: float
    z0: float
    x1: float
    y1: float
    z1: float
    role: str
    front_role: str | None = None


@dataclass(frozen=True)
class Design:
    """A piece of furniture: its parts, its width_m x depth_m footprint and its height_m."""

    kind: str
    width_m: float
    depth_m: float
    height_m: float
    parts: tuple[Part, ...]


def _table(rng: np.random.Generator) -> Design:
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.7, 0.78)
    leg = 0.05
    legs = tuple(Part(x, y, 0.0, x + leg, y + leg, h - 0.04, 'furniture')
                 for x in (0.03, w - leg - 0.03) for y in (0.03, d - leg - 0.03))
    return Design('table', w, d, h, (Part(0, 0, h - 0.04, w, d, h, 'furniture'), *legs))


def _cabinet(rng: np.random.Generator) -> Design:
    w, d, h = rng.uniform(0.6, 1.6), rng.uniform(0.4, 0.65), rng.uniform(0.8, 2.1)
    return Design('cabinet', w, d, h, (Part(0, 0, 0, w, d, h, 'furniture'),))


def _bookshelf(rng: np.random.Generator) -> Design:
    w, d, h = rng.uniform(0.7, 1.6), rng.uniform(0.3, 0.4), rng.uniform(1.5, 2.0)
    return Design('bookshelf', w, d, h, (Part(0, 0, 0, w, d, h, 'furniture', front_role='books'),))


def _sofa(rng: np.random.Generator) -> Design:
    w, d = rng.uniform(1.5, 2.4), rng.uniform(0.8, 1.0)
    seat, back, arm = 0.42, rng.uniform(0.75, 0.9), 0.18
    parts = (Part(0, 0, 0, w, d, seat, 'upholstery'), Part(0, 0, seat, w, 0.22, back, 'upholstery'),
             Part(0, 0.22, seat, arm, d, seat + 0.2, 'upholstery'),
             Part(w - arm, 0.22, seat, w, d, seat + 0.2, 'upholstery'))
    return Design('sofa', w, d, back, parts)


def _bed(rng: np.random.Generator) -> Design:
    w, d = rng.uniform(1.0, 1.9), rng.uniform(1.9, 2.1)
    parts = (Part(0, 0.06, 0, w, d, 0.5, 'upholstery'), Part(0, 0, 0, w, 0.06, 1.0, 'furniture'))
    return Design('bed', w, d, 1.0, parts)


def _crate(rng: np.random.Generator) -> Design:
    w, d, h = rng.uniform(0.3, 0.7, size=3)
    return Design('crate', w, d, h, (Part(0, 0, 0, w, d, h, 'furniture'),))


_DESIGNERS = (_table, _cabinet, _bookshelf, _sofa, _bed, _crate)
_WALL_ONLY = (_cabinet, _bookshelf, _bed)


def place_furniture(plan: FloorPlan, rng: np.random.Generator) -> list[tuple[Design, np.ndarray, np.ndarray]]:
    """Random furniture for the room: [(design, origin_2, x_axis_2)], origin and unit x axis in `map`.

    Every piece stands inside the room, clear of doors, doorways, windows (unless it is lower than
    the sill) and the other pieces, and the walkable space stays connected and roomy.
    """
    room = Polygon(plan.polygon_n2)
    keep_out = _keep_out_zones(plan)
    empty_free_m2 = sum(p.area for p in free_space_parts(plan))
    empty_necks = len(free_space_parts(plan, margin_m=NECK_MARGIN_M))
    n_wanted = int(np.clip(round(room.area / 7.0), 2, 8))
    placed: list[tuple[Design, np.ndarray, np.ndarray]] = []
    footprints: list[Polygon] = []
    for _ in range(8 * n_wanted):
        if len(placed) == n_wanted:
            break
        designer = _DESIGNERS[int(rng.integers(len(_DESIGNERS)))]
        against_wall = designer in _WALL_ONLY or rng.random() < 0.6
        design = designer(rng)
        if against_wall:
            pose = _pose_against_wall(plan, rng, design)
        else:
            pose = _pose_free_standing(plan, rng, design)
        if pose is None:
            continue
        footprint = Polygon(footprint_m2(design, *pose))
        clear_of_windows = design.height_m < min((o.z_bottom_m for o in plan.openings if o.kind == 'window'),
                                                 default=np.inf)
        if (not room.buffer(-0.01).contains(footprint) or footprint.intersects(keep_out['doors'])
                or (not clear_of_windows and footprint.intersects(keep_out['windows']))
                or any(footprint.buffer(0.1).intersects(f) for f in footprints)):
            continue
        obstacles_m2 = [np.asarray(f.exterior.coords) for f in (*footprints, footprint)]
        parts = free_space_parts(plan, obstacles_m2)
        if (len(parts) != 1 or parts[0].area < MIN_FREE_FRACTION * empty_free_m2
                or len(free_space_parts(plan, obstacles_m2, margin_m=NECK_MARGIN_M)) > empty_necks):
            continue
        placed.append((design, *pose))
        footprints.append(footprint)
    return placed


def footprint_m2(design: Design, origin_2: np.ndarray, x_axis_2: np.ndarray) -> np.ndarray:
    """(4, 2) counter-clockwise footprint corners of a placed piece in `map`."""
    y_axis_2 = np.array([-x_axis_2[1], x_axis_2[0]])
    local_42 = np.array([[0, 0], [design.width_m, 0], [design.width_m, design.depth_m], [0, design.depth_m]])
    return origin_2 + local_42[:, :1] * x_axis_2 + local_42[:, 1:] * y_axis_2


def add_furniture(builder: MeshBuilder, palette: Palette, rng: np.random.Generator,
                  placed: list[tuple[Design, np.ndarray, np.ndarray]]) -> None:
    """Mesh every placed piece with materials of the palette (one furniture material per piece)."""
    for design, origin_2, x_axis_2 in placed:
        materials = {'furniture': palette.furniture[int(rng.integers(len(palette.furniture)))],
                     'upholstery': palette.upholstery[int(rng.integers(len(palette.upholstery)))],
                     'books': palette.books}
        x_3 = np.array([x_axis_2[0], x_axis_2[1], 0.0])
        y_3 = np.array([-x_axis_2[1], x_axis_2[0], 0.0])
        z_3 = np.array([0.0, 0.0, 1.0])
        origin_3 = np.array([origin_2[0], origin_2[1], 0.0])
        for part in design.parts:
            corner_3 = origin_3 + part.x0 * x_3 + part.y0 * y_3 + part.z0 * z_3
            a_3, b_3, c_3 = (part.x1 - part.x0) * x_3, (part.y1 - part.y0) * y_3, (part.z1 - part.z0) * z_3
            builder.add_box(corner_3, a_3, b_3, c_3, LABEL_OTHER, materials[part.role])
            if part.front_role is not None:   # 2 mm proud of the +y face, facing the room, texture v down
                front_origin_3 = corner_3 + b_3 + 0.002 * y_3 + 0.03 * a_3 + 0.98 * c_3
                builder.add_quad(front_origin_3, 0.94 * a_3, -0.96 * c_3, LABEL_OTHER, materials[part.front_role])


def _pose_against_wall(plan: FloorPlan, rng: np.random.Generator,
                       design: Design) -> tuple[np.ndarray, np.ndarray] | None:
    """Back of the piece along a random exterior edge (long edges likelier), facing the room; None
    when the piece does not fit or would hide too much of the wall."""
    lengths_n = plan.edge_lengths_n
    edge = int(rng.choice(len(lengths_n), p=lengths_n / lengths_n.sum()))
    slack_m = lengths_n[edge] - design.width_m - 0.1
    if slack_m <= 0 or (design.height_m > TALL_M and design.width_m > TALL_MAX_WALL_SHARE * lengths_n[edge]):
        return None
    p0, p1 = plan.polygon_n2[edge], plan.polygon_n2[(edge + 1) % len(plan.polygon_n2)]
    along_2 = (p1 - p0) / lengths_n[edge]
    inward_2 = np.array([-along_2[1], along_2[0]])
    origin_2 = p0 + along_2 * (0.05 + rng.uniform(0.0, slack_m)) + inward_2 * rng.uniform(*WALL_GAP_RANGE_M)
    return origin_2, along_2


def _pose_free_standing(plan: FloorPlan, rng: np.random.Generator,
                        design: Design) -> tuple[np.ndarray, np.ndarray] | None:
    """Centred on a random point of the walkable space, turned like the room or at a random angle."""
    region = Polygon(plan.polygon_n2).buffer(-WALL_CLEARANCE_M)
    if region.is_empty:
        return None
    lo_x, lo_y, hi_x, hi_y = region.bounds
    centre_2 = rng.uniform([lo_x, lo_y], [hi_x, hi_y])
    if not region.contains(shapely.Point(centre_2)):
        return None
    yaw_rad = plan.rotation_rad + (rng.integers(4) * np.pi / 2 if rng.random() < 0.7 else rng.uniform(0, 2 * np.pi))
    x_axis_2 = np.array([np.cos(yaw_rad), np.sin(yaw_rad)])
    y_axis_2 = np.array([-x_axis_2[1], x_axis_2[0]])
    return centre_2 - 0.5 * design.width_m * x_axis_2 - 0.5 * design.depth_m * y_axis_2, x_axis_2


def _keep_out_zones(plan: FloorPlan) -> dict[str, shapely.Geometry]:
    """Floor areas to keep free: in front of doors and partition doorways ('doors'), under windows ('windows')."""
    zones: dict[str, list] = {'door': [], 'window': []}
    for opening in plan.openings:
        p0 = plan.polygon_n2[opening.edge_index]
        p1 = plan.polygon_n2[(opening.edge_index + 1) % len(plan.polygon_n2)]
        along_2 = (p1 - p0) / np.linalg.norm(p1 - p0)
        inward_2 = np.array([-along_2[1], along_2[0]])
        a = p0 + along_2 * (opening.start_m - 0.1)
        b = p0 + along_2 * (opening.start_m + opening.width_m + 0.1)
        depth_m = DOOR_KEEP_OUT_M if opening.kind == 'door' else 0.4
        zones[opening.kind].append(Polygon([a, b, b + inward_2 * depth_m, a + inward_2 * depth_m]))
    if len(plan.interior_walls_k22):
        gap_ends_22 = np.array([plan.interior_walls_k22[0, 1], plan.interior_walls_k22[1, 0]])
        zones['door'].append(MultiLineString([gap_ends_22]).buffer(DOOR_KEEP_OUT_M))
        zones['door'].append(MultiLineString(list(plan.interior_walls_k22)).buffer(0.1))
    return {'doors': shapely.union_all(zones['door']) if zones['door'] else box(0, 0, 0, 0),
            'windows': shapely.union_all(zones['window']) if zones['window'] else box(0, 0, 0, 0)}
