"""Closed room polygon from wall instances (paper, "Perimeter estimation").

Walls are ordered by a closed shortest tour (nearest neighbour, then 2-opt, Croes 1958) through
their medians (the paper) or their endpoints, consecutive near-collinear walls of the tour are merged, consecutive lines
are intersected into corners, and two consecutive parallel walls are joined by an inferred
orthogonal segment. XY of `map`, metres.
"""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from ..errors import ConfigError, InputError
from ..types import WallSupport
from .lines import Line2, angle_between_rad, intersect, line_through
from .walls import Wall, can_merge, merge


TOUR_MODES = ('endpoints', 'medians')
_FORCED = -1e6      # cost of the edge between a wall's own endpoints: the tour always takes it


def shortest_tour(dist_kk: np.ndarray) -> list[int]:
    """Closed tour through all k nodes of a symmetric cost matrix: nearest-neighbour start,
    improved by 2-opt moves (Croes 1958) until no reversal of a sub-path lowers the cost."""
    k = len(dist_kk)
    order, left = [0], set(range(1, k))
    while left:
        nxt = min(left, key=lambda j: dist_kk[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    tour = np.array(order)
    improved = True
    while improved and k > 3:
        improved = False
        for i in range(k - 2):
            js = np.arange(i + 2, k if i > 0 else k - 1)
            if len(js) == 0:
                continue
            a, b, c, d = tour[i], tour[i + 1], tour[js], tour[(js + 1) % k]
            gain_j = dist_kk[a, c] + dist_kk[b, d] - dist_kk[a, b] - dist_kk[c, d]
            best = int(np.argmin(gain_j))
            if gain_j[best] < -1e-9:
                j = int(js[best])
                tour[i + 1:j + 1] = tour[i + 1:j + 1][::-1]
                improved = True
    return [int(t) for t in tour]


def wall_tour(walls: list[Wall], through: str = 'endpoints') -> list[int]:
    """Order of the walls around the room.

    'medians' (the paper): shortest closed tour through the wall medians. 'endpoints': the tour
    visits both endpoints of every wall in a row and pays the gaps between the walls, so a wall
    connects to the walls at its two ends; this keeps deep, narrow notches, where the median of
    a notch side is closer to the opposite side than to the walls it meets.
    """
    if through == 'medians':
        medians_k2 = np.array([w.median_2 for w in walls])
        return shortest_tour(np.linalg.norm(medians_k2[:, None] - medians_k2[None], axis=2))
    if through != 'endpoints':
        raise ConfigError(f'unknown tour mode {through!r}; use one of {", ".join(TOUR_MODES)}')
    ends_m2 = np.vstack([w.endpoints_22 for w in walls])
    dist_mm = np.linalg.norm(ends_m2[:, None] - ends_m2[None], axis=2)
    own = np.arange(0, len(ends_m2), 2)
    dist_mm[own, own + 1] = dist_mm[own + 1, own] = _FORCED
    order = []
    for node in shortest_tour(dist_mm):
        if node // 2 not in order:
            order.append(node // 2)
    return order


def merge_consecutive(walls: list[Wall], *, theta_merge_rad: float, e_merge_m: float,
                      trim_m: float) -> list[Wall]:
    """Merge neighbours of a closed wall sequence that pass the paper's merge test (one wall
    interrupted by a door or an unseen part). Non-neighbours are never merged, so the collinear
    arm ends of a U room stay two walls."""
    walls = list(walls)
    i = 0
    while len(walls) > 2 and i < len(walls):
        j = (i + 1) % len(walls)
        if can_merge(walls[i], walls[j], theta_merge_rad, e_merge_m):
            walls[min(i, j)] = merge(walls[i], walls[j], trim_m)
            del walls[max(i, j)]
            i = max(i - 1, 0)
        else:
            i += 1
    return walls


def _end_away_from(wall: Wall, other: Wall) -> np.ndarray:
    """The endpoint of `wall` farther from `other`'s endpoints: where `wall` leaves a tour
    that came from `other` (or enters one that goes on to `other`)."""
    ends_22 = wall.endpoints_22
    d_22 = np.linalg.norm(ends_22[:, None, :] - other.endpoints_22[None, :, :], axis=2)
    return ends_22[int(np.argmax(d_22.min(axis=1)))]


def _extension_m(wall: Wall, point_2: np.ndarray) -> float:
    """How far (metres) `point_2`, on the wall's line, lies beyond the wall's observed extent."""
    lo, hi = wall.t_range_m
    t = float(wall.line.project_m(point_2[None])[0])
    return max(lo - t, t - hi, 0.0)


def corners_from_walls(walls: list[Wall], parallel_rad: float,
                       max_extension_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Corners (n, 2) of the closed wall sequence, vertex i starting edge i, and (n,) bool:
    edge i lies on a wall (False: inferred).

    Consecutive walls within `parallel_rad` of parallel are joined by an inferred segment
    orthogonal to the first, halfway between the end of the first and the start of the second.
    With `max_extension_m`, two walls whose lines meet farther than that beyond the observed
    extent of either are joined by an inferred straight segment from the end of the first to
    the start of the second instead (a gap where a wall was never seen).
    """
    vertices, measured = [], []
    k = len(walls)
    for i in range(k):
        a, b = walls[i], walls[(i + 1) % k]
        measured.append(True)
        corner = None
        if angle_between_rad(a.line.angle_rad, b.line.angle_rad) > parallel_rad:
            corner = intersect(a.line, b.line)
        if corner is not None and (max_extension_m is None
                                   or max(_extension_m(a, corner), _extension_m(b, corner)) <= max_extension_m):
            vertices.append(corner)
            continue
        end_a, start_b = _end_away_from(a, walls[i - 1]), _end_away_from(b, walls[(i + 2) % k])
        if corner is not None:      # a gap: bridged end to start
            vertices.extend([end_a, start_b])
            measured.append(False)
            continue
        middle_2 = 0.5 * (end_a + start_b)
        join = Line2(normal_2=a.line.direction_2, offset_m=float(a.line.direction_2 @ middle_2))
        vertices.extend([intersect(a.line, join), intersect(join, b.line)])
        measured.append(False)
    # Vertex i above ends edge i; rotate so that vertex i starts edge i.
    vertices_n2 = np.roll(np.array(vertices), 1, axis=0)
    return vertices_n2, np.array(measured)


def _edge_support(start_2: np.ndarray, end_2: np.ndarray, points_n2: np.ndarray, band_m: float,
                  bin_m: float) -> tuple[int, float]:
    """(number of points within band_m of the segment, length in metres of the segment covered
    by them at a resolution of bin_m)."""
    length_m = float(np.linalg.norm(end_2 - start_2))
    if length_m <= 0:
        return 0, 0.0
    direction_2 = (end_2 - start_2) / length_m
    rel_n2 = points_n2 - start_2
    t_n = rel_n2 @ direction_2
    off_n = np.abs(rel_n2 @ np.array([-direction_2[1], direction_2[0]]))
    near = (off_n <= band_m) & (t_n >= 0) & (t_n <= length_m)
    bins = np.unique(np.minimum((t_n[near] / bin_m).astype(np.int64), int(length_m // bin_m)))
    return int(near.sum()), float(min(len(bins) * bin_m, length_m))


def _drop_redundant_vertices(vertices_n2: np.ndarray, measured_n: np.ndarray,
                             tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Remove repeated vertices and vertices within tol_m of the line through their neighbours;
    an edge made of a measured and an inferred part counts as measured."""
    vertices, measured = list(vertices_n2), list(measured_n)
    changed = True
    while changed and len(vertices) > 3:
        changed = False
        n = len(vertices)
        for i in range(n):
            prev, cur, nxt = vertices[i - 1], vertices[i], vertices[(i + 1) % n]
            chord = nxt - prev
            chord_len = float(np.linalg.norm(chord))
            if chord_len < tol_m:
                deviation = float(np.linalg.norm(cur - prev))
            else:
                deviation = abs(float(chord[0] * (cur - prev)[1] - chord[1] * (cur - prev)[0])) / chord_len
            on_chord = float((cur - prev) @ chord) >= -tol_m and float((nxt - cur) @ chord) >= -tol_m
            if (deviation < tol_m and on_chord) or float(np.linalg.norm(cur - prev)) < tol_m:
                measured[i - 1] = measured[i - 1] or measured[i]
                del vertices[i], measured[i]
                changed = True
                break
    return np.array(vertices), np.array(measured, dtype=bool)


def straighten(vertices_n2: np.ndarray, measured_n: np.ndarray, tol_m: float,
               max_turn_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The polygon without its corners that are none: a vertex where the outline turns by less
    than max_turn_rad and that lies within tol_m of the line through its two neighbours (one wall
    fitted twice, bent by the noise of its points), the flattest first; an edge made of a measured
    and an inferred part counts as measured. The estimator gives its support band as tol_m, so
    the outline moves by less than the points could tell."""
    vertices, measured = list(vertices_n2), list(measured_n)
    while len(vertices) > 3:
        n, flattest, least_m = len(vertices), -1, tol_m
        for i in range(n):
            prev_2, cur_2, next_2 = vertices[i - 1], vertices[i], vertices[(i + 1) % n]
            in_2, out_2 = cur_2 - prev_2, next_2 - cur_2
            norms = float(np.linalg.norm(in_2) * np.linalg.norm(out_2))
            if norms <= 0 or np.arccos(np.clip(float(in_2 @ out_2) / norms, -1.0, 1.0)) >= max_turn_rad:
                continue
            off_m = float(line_through(prev_2, next_2).distances_m(cur_2[None])[0])
            if off_m < least_m:
                flattest, least_m = i, off_m
        if flattest < 0:
            break
        measured[flattest - 1] = measured[flattest - 1] or measured[flattest]
        del vertices[flattest], measured[flattest]
    return np.array(vertices), np.array(measured, dtype=bool)


GAP_EXTENSIONS_M = (3.0, 1.5, 0.75)   # retries of a tour that does not close: bridge gaps beyond these
MIN_HULL_FRACTION = 0.25               # a ring enclosing less of the walls' convex hull is no room


def _simple_ring(walls: list[Wall], parallel_rad: float, collinear_tol_m: float, max_extension_m: float | None,
                 hull_m2: float) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices, measured, '') of the walls' polygon, or (.., .., why) when it is not simple or
    encloses less than MIN_HULL_FRACTION of hull_m2."""
    vertices_n2, measured_n = corners_from_walls(walls, parallel_rad, max_extension_m)
    vertices_n2, measured_n = _drop_redundant_vertices(vertices_n2, measured_n, collinear_tol_m)
    if len(vertices_n2) < 3:
        return vertices_n2, measured_n, f'they close into only {len(vertices_n2)} corner(s)'
    ring = Polygon(vertices_n2)
    if not ring.is_valid or ring.area <= 0:
        return vertices_n2, measured_n, f'they do not close into a simple polygon ({shapely.is_valid_reason(ring)})'
    if ring.area < MIN_HULL_FRACTION * hull_m2:
        return vertices_n2, measured_n, (f'they close into {ring.area:.1f} m2, too little of the '
                                         f'{hull_m2:.1f} m2 they span')
    return vertices_n2, measured_n, ''


def polygon_from_walls(walls: list[Wall], points_n2: np.ndarray, *, parallel_rad: float,
                       support_band_m: float, collinear_tol_m: float = 0.01,
                       bin_m: float = 0.1) -> tuple[np.ndarray, tuple[WallSupport, ...]]:
    """Simple counter-clockwise polygon (n, 2) without collinear vertices, and the support of
    each edge (edge i = vertex i -> i+1) by `points_n2` within `support_band_m`.

    Consecutive walls meet where their lines intersect. When that ring is not simple (a room seen
    in part, whose walls' lines cross far from where they were seen), intersections farther than
    GAP_EXTENSIONS_M beyond the observed walls are replaced by inferred straight bridges, and if
    the ring still crosses itself (or encloses less than MIN_HULL_FRACTION of the convex hull of
    all the walls' ends) the wall with the fewest points is left out, until a simple ring of at least three
    walls is found.

    Raises InputError when the walls do not close into a simple polygon.
    """
    walls = list(walls)
    hull_m2 = shapely.MultiPoint(np.vstack([w.endpoints_22 for w in walls])).convex_hull.area
    first_reason = ''
    while True:
        for max_extension_m in (None, *GAP_EXTENSIONS_M):
            vertices_n2, measured_n, reason = _simple_ring(walls, parallel_rad, collinear_tol_m, max_extension_m,
                                                           hull_m2)
            first_reason = first_reason or reason
            if not reason:
                break
        if not reason or len(walls) <= 3:
            break
        del walls[int(np.argmin([len(w.points_k2) for w in walls]))]
    if reason:
        raise InputError(f'the walls found do not close: {first_reason}; '
                         'the room is seen too partially: record the missing walls')
    if Polygon(vertices_n2).exterior.is_ccw is False:
        vertices_n2 = vertices_n2[::-1]
        measured_n = np.roll(measured_n[::-1], -1)
    return vertices_n2, edge_supports(vertices_n2, measured_n, points_n2, support_band_m, bin_m)


def edge_supports(vertices_n2: np.ndarray, measured_n: np.ndarray, points_n2: np.ndarray, band_m: float,
                  bin_m: float = 0.1) -> tuple[WallSupport, ...]:
    """The support of each edge i (vertex i -> i+1) of a closed polygon by the points within band_m;
    measured_n (n,) bool says which edges lie on a wall."""
    supports = []
    for i in range(len(vertices_n2)):
        n_points, observed_m = _edge_support(vertices_n2[i], vertices_n2[(i + 1) % len(vertices_n2)],
                                             points_n2, band_m, bin_m)
        supports.append(WallSupport(n_points=n_points, observed_length_m=observed_m, measured=bool(measured_n[i])))
    return tuple(supports)
