"""The published perimeter over time: per-wall and per-corner support with stamps, and walls that
keep their place.

A new estimate is matched edge by edge to the previous published perimeter. A measured wall whose
new line lies within `offset_m` and `angle_deg` of its previous line, and whose observed length grew
by less than `growth` (a fraction) since its line was last fitted, is held: it keeps its previous
line, and the corners are re-intersected from the lines. So walls already well observed keep their
place when a new part of the room comes into view; a wall that gained much evidence is re-fitted.
XY of `map`, metres; stamps in nanoseconds of the wall-point clouds.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from shapely.geometry import Polygon

from ..config import setting
from ..errors import ConfigError
from ..state import StateError
from ..types import PerimeterEstimate, WallSupport
from .lines import Line2, angle_between_rad, intersect, line_through


@dataclass(frozen=True)
class HoldConfig:
    """enabled: hold well-observed walls (False: every estimate is published as it comes).
    offset_m / angle_deg: a new wall line this close to the previous one is the same wall.
    growth: hold it when its observed length grew by less than this fraction since its last fit.
    max_corner_shift_m: a held result whose corners move farther than this from the new estimate's
    is rejected (the new estimate is used). corner_radius_m / corner_min_points: a corner is measured
    when both its walls are and at least corner_min_points wall points lie within corner_radius_m."""

    enabled: bool = setting(True, 'walls that barely moved and grew little keep their place', name='hold_walls')
    offset_m: float = setting(0.05,
                              'a wall line this close to the previous one is the same wall (m)', (0.0, 1.0),
                              name='hold_offset_m')
    angle_deg: float = setting(1.5, '... and this close in angle (deg)', (0.0, 44.0), name='hold_angle_deg')
    growth: float = setting(0.15,
                            'hold it while its observed length grew by less than this fraction since its last fit',
                            (0.0, 10.0), name='hold_growth')
    max_corner_shift_m: float = 0.5
    corner_radius_m: float = setting(0.3, 'wall points within this of a corner are its support (m)', (0.01, 2.0))
    corner_min_points: int = 5

    def __post_init__(self) -> None:
        if not (self.offset_m >= 0 and 0 <= self.angle_deg < 45 and self.growth >= 0 and self.corner_radius_m > 0
                and self.max_corner_shift_m > 0):
            raise ConfigError(f'hold parameters out of range: {self}')


@dataclass(frozen=True)
class TrackedWall:
    """Edge i of the perimeter (vertex i -> i+1). n_points / observed_length_m / measured as in
    WallSupport (of the latest estimate); last_update_ns: stamp of the cloud whose fit last placed
    this wall (held walls keep theirs); fit_length_m: observed length at that fit."""

    n_points: int
    observed_length_m: float
    measured: bool
    last_update_ns: int
    fit_length_m: float
    open: bool = False

    def describe(self) -> str:
        kind = 'open (no wall seen)' if self.open else 'measured' if self.measured else 'inferred'
        return f'{kind}: {self.observed_length_m:.2f} m seen, {self.n_points} pts, t {self.last_update_ns * 1e-9:.1f} s'


@dataclass(frozen=True)
class TrackedCorner:
    """Vertex i (between edges i-1 and i): n_points wall points within corner_radius_m (XY);
    measured: both walls measured and the corner itself observed; last_update_ns: the later of
    its two walls' stamps."""

    n_points: int
    measured: bool
    last_update_ns: int


@dataclass(frozen=True)
class TrackedPerimeter:
    """The published perimeter: counter-clockwise polygon_n2 (metres), one TrackedWall per edge,
    one TrackedCorner per vertex, the stamp of the cloud it came from, and how many walls were held."""

    polygon_n2: np.ndarray
    walls: tuple[TrackedWall, ...]
    corners: tuple[TrackedCorner, ...]
    stamp_ns: int
    held: int = 0

    @property
    def closed(self) -> bool:
        return not any(w.open for w in self.walls)

    def estimate(self) -> PerimeterEstimate:
        """As a PerimeterEstimate (for perimeter.json, exports)."""
        return PerimeterEstimate(self.polygon_n2, tuple(WallSupport(w.n_points, w.observed_length_m, w.measured,
                                                                    w.open) for w in self.walls))

    def to_json(self) -> dict:
        return {'stamp_ns': int(self.stamp_ns), 'polygon': self.polygon_n2.tolist(),
                'walls': [asdict(w) for w in self.walls], 'corners': [asdict(c) for c in self.corners]}

    @classmethod
    def from_json(cls, doc: dict, source: str = 'the state') -> 'TrackedPerimeter':
        """Inverse of to_json; StateError naming `source` when the document is not one."""
        try:
            polygon_n2 = np.asarray(doc['polygon'], dtype=np.float64).reshape(-1, 2)
            walls = tuple(TrackedWall(int(w['n_points']), float(w['observed_length_m']), bool(w['measured']),
                                      int(w['last_update_ns']), float(w['fit_length_m']), bool(w.get('open', False)))
                          for w in doc['walls'])
            corners = tuple(TrackedCorner(int(c['n_points']), bool(c['measured']), int(c['last_update_ns']))
                            for c in doc['corners'])
            stamp_ns = int(doc['stamp_ns'])
        except (KeyError, TypeError, ValueError) as err:
            raise StateError(f'{source} is not a saved perimeter ({err!r}); delete it or save again') from err
        if not (len(polygon_n2) >= 3 and len(walls) == len(corners) == len(polygon_n2)
                and np.isfinite(polygon_n2).all()):
            raise StateError(f'{source} holds an inconsistent perimeter ({len(polygon_n2)} vertices, '
                             f'{len(walls)} walls, {len(corners)} corners); delete it or save again')
        return cls(polygon_n2, walls, corners, stamp_ns)


def _edge_lines(polygon_n2: np.ndarray) -> list[tuple[Line2, np.ndarray, np.ndarray]]:
    """(line, start, end) of each edge i -> i+1."""
    return [(line_through(a, b), a, b) for a, b in zip(polygon_n2, np.roll(polygon_n2, -1, axis=0))]


def _same_wall(new: tuple, old: tuple, offset_m: float, angle_rad: float) -> float | None:
    """Distance (metres) of the new edge's middle to the old line when the two edges are the same
    wall (parallel within angle_rad, within offset_m, overlapping along it), else None."""
    (line_n, a_n, b_n), (line_o, a_o, b_o) = new, old
    if angle_between_rad(line_n.angle_rad, line_o.angle_rad) > angle_rad:
        return None
    dist_m = float(line_o.distances_m((0.5 * (a_n + b_n))[None])[0])
    t_n, t_o = sorted(line_o.project_m(np.array([a_n, b_n]))), sorted(line_o.project_m(np.array([a_o, b_o])))
    overlap_m = min(t_n[1], t_o[1]) - max(t_n[0], t_o[0])
    return dist_m if dist_m <= offset_m and overlap_m > 0 else None


def _corners(polygon_n2: np.ndarray, walls: list[TrackedWall], points_n2: np.ndarray,
             config: HoldConfig) -> tuple[TrackedCorner, ...]:
    out = []
    for i, v in enumerate(polygon_n2):
        n = int((np.linalg.norm(points_n2 - v, axis=1) <= config.corner_radius_m).sum()) if len(points_n2) else 0
        prev, nxt = walls[i - 1], walls[i]
        out.append(TrackedCorner(n, prev.measured and nxt.measured and n >= config.corner_min_points,
                                 max(prev.last_update_ns, nxt.last_update_ns)))
    return tuple(out)


def track(previous: TrackedPerimeter | None, estimate: PerimeterEstimate, points_n2: np.ndarray, stamp_ns: int,
          config: HoldConfig = HoldConfig()) -> TrackedPerimeter:
    """The perimeter to publish for a new estimate (from the cloud at stamp_ns whose XY wall points
    are points_n2), holding the walls of `previous` that the new estimate barely moved."""
    polygon_n2 = np.asarray(estimate.polygon_n2, dtype=np.float64)
    supports = estimate.walls or tuple(WallSupport(0, 0.0, True) for _ in polygon_n2)
    points_n2 = np.asarray(points_n2, dtype=np.float64).reshape(-1, 2)
    new_edges = _edge_lines(polygon_n2)
    fresh = [TrackedWall(s.n_points, s.observed_length_m, s.measured, int(stamp_ns), s.observed_length_m, s.open)
             for s in supports]
    if previous is None or not config.enabled:
        return TrackedPerimeter(polygon_n2, tuple(fresh), _corners(polygon_n2, fresh, points_n2, config), stamp_ns)
    old_edges = _edge_lines(previous.polygon_n2)
    lines, walls, held = [], [], 0
    for i, (edge, s) in enumerate(zip(new_edges, supports)):
        match = None
        if s.measured:
            dists = {j: _same_wall(edge, old, config.offset_m, np.deg2rad(config.angle_deg))
                     for j, old in enumerate(old_edges) if previous.walls[j].measured}
            dists = {j: d for j, d in dists.items() if d is not None}
            match = min(dists, key=dists.get) if dists else None
        if match is not None and s.observed_length_m <= previous.walls[match].fit_length_m * (1.0 + config.growth):
            old = previous.walls[match]
            lines.append(old_edges[match][0])
            walls.append(TrackedWall(s.n_points, s.observed_length_m, True, old.last_update_ns, old.fit_length_m))
            held += 1
        else:
            lines.append(edge[0])
            walls.append(fresh[i])
    if held:
        corners = [intersect(lines[i - 1], lines[i]) for i in range(len(lines))]
        ok = all(c is not None for c in corners)
        if ok:
            held_n2 = np.array(corners)
            ring = Polygon(held_n2)
            ok = (ring.is_valid and ring.exterior.is_ccw and ring.area > 0
                  and float(np.linalg.norm(held_n2 - polygon_n2, axis=1).max()) <= config.max_corner_shift_m)
        if not ok:  # holding would break the polygon: publish the new estimate as it is
            return track(None, estimate, points_n2, stamp_ns, config)
        polygon_n2 = held_n2
    return TrackedPerimeter(polygon_n2, tuple(walls), _corners(polygon_n2, walls, points_n2, config), stamp_ns, held)
