"""Room polygons that leave room for the camera that recorded them.

The camera walked (or was carried) inside the room, so every viewpoint (the camera centre of a
fused frame) lies inside the perimeter, at some clearance from its walls. Where a wall was never
measured (an RGB-only camera leaves plain walls seen from nearby without depth), the polygon's
edge there is a guess: the closing bridge of the tour or an extension of its neighbours. Such a
weak edge is moved outward, parallel to itself, until the viewpoints nearest to it are inside by
`clearance_m`; its neighbours are extended (or shortened) to meet it. An edge that the wall points
cover moves only when at least `min_views_beyond_wall` viewpoints (10 cm cells: a metre of path at
10) lie beyond it: then the camera walked there, and the "wall" is an inner face (the notch side of
a U room taken for its outer wall when the outer wall has no points). When its points lie along
one part of it and the viewpoints beyond it all beyond the other part (the camera walked on past
the wall's end, into an alcove or an arm of the room), only that part moves out, with a step where
the points end. A few viewpoints beyond a measured wall (a look in through a doorway, a pose error)
do not override it. XY of `map`, metres.
"""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import InputError
from ..types import WallSupport
from .lines import angle_between_rad, intersect, line_through
from .polygon import edge_supports

VIEWPOINT_CELL_M = 0.1              # viewpoints closer than this are one
MIN_MEET_RAD = np.deg2rad(10.0)     # a moved edge meets a neighbour at least this far from parallel
MIN_EDGE_M = 0.01                   # a move that shrinks an edge below this is not made
STEP_SHARE = 0.75                   # a wall steps out when this share of its points end before the views


def thin_viewpoints(viewpoints_n2: np.ndarray, cell_m: float = VIEWPOINT_CELL_M) -> np.ndarray:
    """One viewpoint (the cell centre) per occupied cell_m grid cell of the finite rows of (n, 2)."""
    viewpoints_n2 = np.asarray(viewpoints_n2, dtype=np.float64)
    if viewpoints_n2.ndim != 2 or viewpoints_n2.shape[1] != 2:
        raise InputError(f'viewpoints must have shape (n, 2), got {viewpoints_n2.shape}')
    viewpoints_n2 = viewpoints_n2[np.isfinite(viewpoints_n2).all(axis=1)]
    cells_n2 = np.unique(np.floor(viewpoints_n2 / cell_m).astype(np.int64), axis=0)
    return (cells_n2 + 0.5) * cell_m


def weak_edges(polygon_n2: np.ndarray, supports: tuple[WallSupport, ...], min_cover: float) -> np.ndarray:
    """(n,) bool: edge i is inferred, or its points cover less than min_cover of its length."""
    length_n = np.linalg.norm(np.roll(polygon_n2, -1, axis=0) - polygon_n2, axis=1)
    return np.array([not s.measured or s.observed_length_m < min_cover * length
                     for s, length in zip(supports, length_n)])


def _step_at_m(start_2: np.ndarray, end_2: np.ndarray, points_n2: np.ndarray, beyond_k2: np.ndarray,
                band_m: float, clearance_m: float) -> tuple[float, bool] | None:
    """Where along the edge start -> end (metres from start) a measured wall steps out to leave
    room for the viewpoints beyond it (k, 2), and whether the part after that point moves (else
    the part before it). The camera walked on past one end of the wall: STEP_SHARE of the wall's
    points (those within band_m of the edge) lie before the viewpoints (clearance_m short of the
    first), and the step is where they end. None: the viewpoints are not beyond one end of the
    wall, and the whole edge moves."""
    length_m = float(np.linalg.norm(end_2 - start_2))
    direction_2 = (end_2 - start_2) / length_m
    rel_n2 = points_n2 - start_2
    t_n = rel_n2 @ direction_2
    near_n = (np.abs(rel_n2 @ np.array([-direction_2[1], direction_2[0]])) <= band_m) & (t_n >= 0) & (t_n <= length_m)
    if not near_n.any():
        return None
    t_n, t_k = t_n[near_n], (beyond_k2 - start_2) @ direction_2
    for after, before_n in ((True, t_n < t_k.min() - clearance_m), (False, t_n > t_k.max() + clearance_m)):
        if before_n.mean() >= STEP_SHARE:
            step_m = float(t_n[before_n].max() if after else t_n[before_n].min())
            if MIN_EDGE_M < step_m < length_m - MIN_EDGE_M:
                return step_m, after
    return None


def _moved(polygon_n2: np.ndarray, measured_n: np.ndarray, edge: int, offset_2: np.ndarray,
           step: tuple[float, bool] | None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, measured flags of the edges) of the ccw polygon with edge `edge` moved by offset_2,
    its neighbours extended (or shortened) to meet it; with a step (`_step_at_m`), only the part
    of the edge beyond the step moves, and the step joins it to the part that stays."""
    n = len(polygon_n2)
    start_n2, end_n2 = polygon_n2, np.roll(polygon_n2, -1, axis=0)
    new_line = line_through(start_n2[edge] + offset_2, end_n2[edge] + offset_2)
    before, after = (edge - 1) % n, (edge + 1) % n
    moved_n2 = polygon_n2.copy()
    for vertex, neighbour_line in ((edge, line_through(start_n2[before], end_n2[before])),
                                   (after, line_through(start_n2[after], end_n2[after]))):
        if step is not None and step[1] == (vertex == edge):
            continue                     # the end of the wall that stays
        # A neighbour nearly parallel to the moved edge would meet it far away: shift the corner instead.
        corner_2 = intersect(neighbour_line, new_line) \
            if angle_between_rad(neighbour_line.angle_rad, new_line.angle_rad) > MIN_MEET_RAD else None
        moved_n2[vertex] = polygon_n2[vertex] + offset_2 if corner_2 is None else corner_2
    moved_measured_n = measured_n.copy()
    moved_measured_n[edge] = False       # no longer on the points it was fitted to
    if step is None:
        return moved_n2, moved_measured_n
    step_m, moves_after = step
    direction_2 = (end_n2[edge] - start_n2[edge]) / np.linalg.norm(end_n2[edge] - start_n2[edge])
    step_2 = start_n2[edge] + step_m * direction_2
    # moves after: start, step, step moved, [end moved]; before: [start moved], step moved, step, end
    inserted_22 = np.array([step_2, step_2 + offset_2] if moves_after else [step_2 + offset_2, step_2])
    moved_measured_n = np.insert(measured_n, edge + 1, [False, False])
    moved_measured_n[edge + (2 if moves_after else 0)] = False       # the moved part; the other stays
    return np.insert(moved_n2, edge + 1, inserted_22, axis=0), moved_measured_n


def enclose_viewpoints(polygon_n2: np.ndarray, supports: tuple[WallSupport, ...], viewpoints_n2: np.ndarray,
                       points_n2: np.ndarray, *, clearance_m: float, min_cover: float, support_band_m: float,
                       min_views_beyond_wall: int = 0) -> tuple[np.ndarray, tuple[WallSupport, ...]]:
    """The counter-clockwise polygon (n, 2) with its weak edges (see `weak_edges`), and the edges
    with at least min_views_beyond_wall viewpoints outside beyond them (0: none), moved out so that
    the viewpoints (m, 2) nearest to them lie at least clearance_m inside, and the supports of its
    edges by points_n2 recomputed; a moved edge is inferred (measured False). Each edge moves at most
    once, the one needing the largest move first; a move that would make the polygon non-simple, flip
    it or shrink an edge to nothing is not made. A measured edge whose viewpoints beyond lie beyond
    one end of its points only moves that end's part (`_step_at_m`): two vertices more, the moved
    part and the step inferred."""
    polygon_n2 = np.array(polygon_n2, dtype=np.float64)
    n = len(polygon_n2)
    if len(viewpoints_n2) == 0 or n < 3:
        return polygon_n2, supports
    weak_n = weak_edges(polygon_n2, supports, min_cover)
    views = shapely.points(viewpoints_n2)
    tried: set[int] = set()
    measured_n = np.array([s.measured for s in supports])
    moved = False
    while len(tried) < n:
        ring = Polygon(polygon_n2)
        depth_m = np.where(shapely.contains(ring, views), 1.0, -1.0) * shapely.distance(views, ring.exterior)
        short = np.flatnonzero(depth_m < clearance_m)
        if len(short) == 0:
            break
        start_n2, end_n2 = polygon_n2, np.roll(polygon_n2, -1, axis=0)
        edges = shapely.linestrings(np.stack([start_n2, end_n2], axis=1))
        nearest_m = np.argmin(shapely.distance(edges[None, :], views[short, None]), axis=1)
        direction_n2 = (end_n2 - start_n2) / np.linalg.norm(end_n2 - start_n2, axis=1, keepdims=True)
        inward_n2 = np.stack([-direction_n2[:, 1], direction_n2[:, 0]], axis=1)    # left of a ccw edge
        shift_n = np.zeros(n)
        beyond_n = np.bincount(nearest_m[depth_m[short] < 0], minlength=n)
        beyond_wall_n = (beyond_n >= min_views_beyond_wall) if min_views_beyond_wall > 0 else np.zeros(n, bool)
        movable_n = weak_n | beyond_wall_n
        for view, edge in zip(short, nearest_m):
            if movable_n[edge] and edge not in tried:
                need_m = clearance_m - float(inward_n2[edge] @ (viewpoints_n2[view] - start_n2[edge]))
                shift_n[edge] = max(shift_n[edge], need_m)
        if not shift_n.max() > 0:
            break
        edge = int(np.argmax(shift_n))
        tried.add(edge)
        offset_2 = -shift_n[edge] * inward_n2[edge]
        step = None
        if not weak_n[edge] and beyond_wall_n[edge]:
            beyond_k = short[(nearest_m == edge) & (depth_m[short] < 0)]
            step = _step_at_m(start_n2[edge], end_n2[edge], points_n2, viewpoints_n2[beyond_k], support_band_m,
                              clearance_m)
        for candidate_step in ((step, None) if step is not None else (None,)):    # the whole edge if a step fails
            candidate_n2, candidate_measured_n = _moved(polygon_n2, measured_n, edge, offset_2, candidate_step)
            candidate = Polygon(candidate_n2)
            shortest_m = float(np.linalg.norm(np.roll(candidate_n2, -1, axis=0) - candidate_n2, axis=1).min())
            if candidate.is_valid and candidate.exterior.is_ccw and candidate.area > ring.area \
                    and shortest_m >= MIN_EDGE_M:
                polygon_n2, measured_n, moved = candidate_n2, candidate_measured_n, True
                if candidate_step is not None:     # edges after the split are renumbered; its three parts done
                    tried = {i if i <= edge else i + 2 for i in tried} | {edge, edge + 1, edge + 2}
                    weak_n = np.insert(weak_n, edge + 1, [True, True])
                    n += 2
                break
    if not moved:
        return polygon_n2, supports
    return polygon_n2, edge_supports(polygon_n2, measured_n, points_n2, support_band_m)
