"""Camera paths of a person or a robot scanning a room: smooth walks between viewpoints that
together see every exterior wall, with slow look-around sweeps at each.

Plan (2D, `map`): viewpoints are chosen greedily from a grid over the walkable space until every
exterior edge is seen well (sight lines inside the room, not through partitions, not grazing); they
are visited in the shortest order along grid paths that keep to the middle of the free space. At a
viewpoint the camera sweeps its yaw over the angular span of the walls assigned to it while drifting
sideways a little (so that multi-view stereo gets a baseline). Spare time is spent visiting more
viewpoints. Positions and yaw are then Gaussian-smoothed; eye height, pitch and roll get slow
random variation (and a walking bob for 'walk').

'spin' stands still and turns: a person looking around the room from one spot, a robot spinning in
place. The spot is the viewpoint that sees the most of the exterior walls; the camera turns
SPIN_TURNS times around at a steady rate while nodding between SPIN_PITCH_DEG below the horizon
(so the floor line stays in view), with no translation at all: no parallax for stereo.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from shapely.geometry import LineString, Polygon

from ..errors import InputError
from .freespace import WALL_CLEARANCE_M, free_space_parts, line_of_sight_region, segment_blocked_by, segments_within
from .rooms import FloorPlan

PATH_KINDS = ('walk', 'robot', 'fast', 'spin')
GRID_STEP_M = 0.1                # path planning grid
CANDIDATE_STEP_M = 0.3           # viewpoint candidates
SAMPLES_PER_EDGE = 8            # points per exterior edge that the viewpoints must see between them
MIN_NEW_SAMPLES = 2              # a viewpoint is added only if it sees this many samples not yet seen
MIN_VIEW_COSINE = 0.2            # a point is seen when in sight at no more than ~78 degrees from the wall normal
MAX_VIEW_DISTANCE_M = 9.0


@dataclass(frozen=True)
class MotionStyle:
    """How a kind of camera carrier moves. Speeds in m/s, rates in deg/s, heights in m, angles in deg."""

    speed_range: tuple[float, float]
    scan_rate_range: tuple[float, float]
    eye_height_range: tuple[float, float]
    pitch_base_range: tuple[float, float]
    pitch_swing_deg: float
    roll_swing_deg: float
    bob_m: float
    drift_m: float
    smoothing_s: float = 0.35                 # Gaussian sigma of the position and yaw smoothing
    snap_turns: bool = False                  # face the way of travel, turning at once at route corners


MOTION_STYLES = {
    'walk': MotionStyle((0.4, 0.75), (30.0, 42.0), (1.45, 1.7), (-12.0, -3.0), 8.0, 1.5, 0.012, 0.8),
    'robot': MotionStyle((0.3, 0.6), (25.0, 40.0), (1.2, 1.35), (-8.0, 0.0), 2.0, 0.0, 0.0, 0.5),
    # a headset on a hurried walker: 1.5-2 m/s, quick head turns at corners (several hundred deg/s
    # for a frame or two), fast look-around sweeps
    'fast': MotionStyle((1.5, 2.0), (120.0, 200.0), (1.5, 1.75), (-12.0, -3.0), 10.0, 3.0, 0.025, 0.8,
                        smoothing_s=0.03, snap_turns=True),
}
SNAP_TURN_S = 0.12                            # a snap turn of up to 90 degrees takes this long
SPIN_TURNS = 1.1                              # turns of a 'spin' path
SPIN_PITCH_DEG = (10.0, 40.0)                 # its nod, degrees below the horizon
SPIN_EYE_HEIGHT_M = (1.25, 1.6)
SPIN_NOD_PERIOD_S = (3.0, 6.0)


def camera_path(plan: FloorPlan, rng: np.random.Generator, n_frames: int, rate_hz: float = 15.0,
                kind: str = 'walk', obstacles_m2: Sequence[np.ndarray] = (), hfov_deg: float = 65.0,
                occluders_m2: Sequence[np.ndarray] = ()) -> np.ndarray:
    """(n_frames, 4, 4) float64 `world_T_cam` poses (camera optical frame -> `map`) at `rate_hz`.

    kind: 'walk' (hand-held at head height, with bob and roll), 'robot' (steady, lower), 'fast'
    (1.5-2 m/s, facing the way of travel with snap turns of several hundred deg/s at corners) or
    'spin' (one spot, turning SPIN_TURNS times around while nodding; see the module docstring).
    obstacles_m2: furniture footprints ((m, 2) polygons) to stay out of; hfov_deg: horizontal field
    of view of the camera, used to aim the sweeps; occluders_m2: footprints of furniture tall enough
    to hide the wall behind it from eye height. The camera keeps >= 0.5 m from walls and
    partitions. Speeds (0.3-0.75 m/s) and yaw rates (<= ~45 deg/s) are nominal when the sequence is
    long enough for the tour (typically 10-25 s); a shorter sequence plays the tour faster so that
    every exterior wall is still seen. Deterministic for a given `rng` state.
    """
    if kind not in MOTION_STYLES and kind != 'spin':
        raise InputError(f'camera path kind {kind!r} is unknown: use one of {PATH_KINDS}')
    if n_frames < 1 or not rate_hz > 0:
        raise InputError(f'camera path needs n_frames >= 1 and rate_hz > 0, got {n_frames} and {rate_hz}')
    parts = free_space_parts(plan, obstacles_m2)
    if not parts:
        raise InputError(f'the room has no walkable space {WALL_CLEARANCE_M} m from its walls: use a larger floor plan')
    region = parts[0]
    duration_s = n_frames / rate_hz

    grid = _Grid(region)
    if not grid.free_g.any():
        raise InputError('the walkable space of the room is narrower than the planning grid: use a larger floor plan')
    candidates_c2 = _candidate_points(grid)
    visible_ces = _visible_samples(plan, candidates_c2, occluders_m2)
    if kind == 'spin':
        return _spin(plan, rng, candidates_c2, visible_ces, n_frames, rate_hz)
    style = MOTION_STYLES[kind]
    tour = _plan_tour(rng, candidates_c2, visible_ces, grid)
    speed_mps = rng.uniform(*style.speed_range)
    scan_rate_rad_s = np.radians(rng.uniform(*style.scan_rate_range))
    keys_k4, tour_s = _keyframes(plan, rng, region, grid, candidates_c2, visible_ces.any(axis=2), tour, style,
                                 speed_mps, scan_rate_rad_s, np.radians(hfov_deg), duration_s)

    # A tour longer than the sequence is played faster, so that it still sees every wall (and
    # finishes 2 sigma before the end, where smoothing would hold back the last sweep).
    t_n = np.arange(n_frames) / rate_hz * max((tour_s + 2 * style.smoothing_s) / duration_s, 1.0)
    sigma_frames = style.smoothing_s * rate_hz
    xy_n2 = np.stack([np.interp(t_n, keys_k4[:, 0], keys_k4[:, i]) for i in (1, 2)], axis=1)
    yaw_n = np.interp(t_n, keys_k4[:, 0], keys_k4[:, 3])
    xy_n2 = ndimage.gaussian_filter1d(xy_n2, sigma_frames, axis=0, mode='nearest')
    yaw_n = ndimage.gaussian_filter1d(yaw_n, sigma_frames, mode='nearest')

    t_s = np.arange(n_frames) / rate_hz
    speed_n = np.linalg.norm(np.gradient(xy_n2, axis=0), axis=1) * rate_hz if n_frames > 1 else np.zeros(1)
    eye_m = min(rng.uniform(*style.eye_height_range), plan.height_m - 0.3)
    z_n = eye_m + style.bob_m * np.clip(speed_n / 0.5, 0, 1) * np.sin(2 * np.pi * 1.8 * t_s + rng.uniform(0, 6.3))
    pitch_n = np.radians(np.clip(rng.uniform(*style.pitch_base_range) + style.pitch_swing_deg * wobble(rng, t_s),
                                 -20.0, 20.0))
    roll_n = np.radians(style.roll_swing_deg * wobble(rng, t_s))
    return poses_from_angles(np.column_stack([xy_n2, z_n]), yaw_n, pitch_n, roll_n)


def _spin(plan: FloorPlan, rng: np.random.Generator, candidates_c2: np.ndarray, visible_ces: np.ndarray,
          n_frames: int, rate_hz: float) -> np.ndarray:
    """Poses of a camera at one spot (the candidate, near-ties at random, that sees the most edge
    samples) turning SPIN_TURNS times around, either way, while nodding within SPIN_PITCH_DEG."""
    seen_c = visible_ces.reshape(len(candidates_c2), -1).sum(axis=1)
    spot_2 = candidates_c2[int(rng.choice(np.flatnonzero(seen_c >= 0.95 * seen_c.max())))]
    t_s = np.arange(n_frames) / rate_hz
    duration_s = max(n_frames / rate_hz, 1e-9)
    yaw_n = rng.uniform(0, 2 * np.pi) + rng.choice([-1.0, 1.0]) * 2 * np.pi * SPIN_TURNS * t_s / duration_s
    low, high = SPIN_PITCH_DEG
    nod_n = 0.5 * (1 - np.cos(2 * np.pi * t_s / rng.uniform(*SPIN_NOD_PERIOD_S) + rng.uniform(0, 2 * np.pi)))
    pitch_n = -np.radians(low + (high - low) * nod_n)
    eye_m = min(rng.uniform(*SPIN_EYE_HEIGHT_M), plan.height_m - 0.3)
    positions_n3 = np.tile([spot_2[0], spot_2[1], eye_m], (n_frames, 1))
    return poses_from_angles(positions_n3, yaw_n, pitch_n, np.zeros(n_frames))


def wobble(rng: np.random.Generator, t_s: np.ndarray) -> np.ndarray:
    """Slow smooth random signal in about [-1, 1]: two sinusoids of 0.04-0.2 Hz."""
    f_hz = rng.uniform(0.04, 0.2, size=2)
    phase = rng.uniform(0, 2 * np.pi, size=2)
    return 0.6 * np.sin(2 * np.pi * f_hz[0] * t_s + phase[0]) + 0.4 * np.sin(2 * np.pi * f_hz[1] * t_s + phase[1])


def poses_from_angles(positions_n3: np.ndarray, yaw_n: np.ndarray, pitch_n: np.ndarray, roll_n: np.ndarray) -> np.ndarray:
    """world_T_cam (n, 4, 4) of optical frames looking along yaw/pitch (pitch > 0 up), rolled about the view."""
    forward_n3 = np.stack([np.cos(yaw_n) * np.cos(pitch_n), np.sin(yaw_n) * np.cos(pitch_n), np.sin(pitch_n)], axis=1)
    right_n3 = np.stack([np.sin(yaw_n), -np.cos(yaw_n), np.zeros_like(yaw_n)], axis=1)   # forward x up, normalised
    down_n3 = np.cross(forward_n3, right_n3)
    c, s = np.cos(roll_n)[:, None], np.sin(roll_n)[:, None]
    world_T_cam = np.tile(np.eye(4), (len(yaw_n), 1, 1))
    world_T_cam[:, :3, 0] = c * right_n3 + s * down_n3
    world_T_cam[:, :3, 1] = -s * right_n3 + c * down_n3
    world_T_cam[:, :3, 2] = forward_n3
    world_T_cam[:, :3, 3] = positions_n3
    return world_T_cam


def _candidate_points(grid: _Grid) -> np.ndarray:
    """(c, 2) viewpoint candidates: every CANDIDATE_STEP_M on the grid, at least one cell in from its border."""
    rows, cols = np.unravel_index(np.arange(grid.free_g.size), grid.shape)
    every = int(round(CANDIDATE_STEP_M / GRID_STEP_M))
    keep_g = grid.free_g & (rows % every == 0) & (cols % every == 0) & (grid.clearance_g > GRID_STEP_M)
    if not keep_g.any():
        keep_g = grid.free_g & (grid.clearance_g == grid.clearance_g[grid.free_g].max())
    return grid.centres_g2[keep_g]


def _visible_samples(plan: FloorPlan, candidates_c2: np.ndarray, occluders_m2: Sequence[np.ndarray]) -> np.ndarray:
    """(c, e, s) bool: candidate c sees sample point s of exterior edge e well: in sight (not through
    partitions or occluders), not grazing, not far."""
    polygon_n2 = plan.polygon_n2
    n_edges = len(polygon_n2)
    ends_e2 = np.roll(polygon_n2, -1, axis=0)
    along_e2 = (ends_e2 - polygon_n2) / np.linalg.norm(ends_e2 - polygon_n2, axis=1, keepdims=True)
    inward_e2 = np.column_stack([-along_e2[:, 1], along_e2[:, 0]])
    fractions_s = (np.arange(SAMPLES_PER_EDGE) + 0.5) / SAMPLES_PER_EDGE
    samples_es2 = (polygon_n2[:, None] + fractions_s[None, :, None] * (ends_e2 - polygon_n2)[:, None]
                   + 0.02 * inward_e2[:, None])
    starts_m2 = np.repeat(candidates_c2, n_edges * SAMPLES_PER_EDGE, axis=0)
    ends_m2 = np.tile(samples_es2.reshape(-1, 2), (len(candidates_c2), 1))
    sight_m2 = starts_m2 - ends_m2
    distance_m = np.linalg.norm(sight_m2, axis=1)
    cosine_m = np.sum(sight_m2 * np.tile(np.repeat(inward_e2, SAMPLES_PER_EDGE, axis=0), (len(candidates_c2), 1)),
                      axis=1) / np.maximum(distance_m, 1e-9)
    good_m = (cosine_m >= MIN_VIEW_COSINE) & (distance_m <= MAX_VIEW_DISTANCE_M)
    sight_region = line_of_sight_region(plan)
    if len(occluders_m2):
        sight_region = sight_region.difference(shapely.union_all([Polygon(o) for o in occluders_m2]))
    good_m[good_m] = (segments_within(sight_region, starts_m2[good_m], ends_m2[good_m])
                      & ~segment_blocked_by(plan.interior_walls_k22, starts_m2[good_m], ends_m2[good_m]))
    return good_m.reshape(len(candidates_c2), n_edges, SAMPLES_PER_EDGE)


class _Grid:
    """8-connected grid over the walkable region, reduced to its largest connected part; steps cost
    more near the border, so that shortest paths keep to the middle of the free space."""

    def __init__(self, region: Polygon) -> None:
        lo_x, lo_y, hi_x, hi_y = region.bounds
        self.shape = (int(np.ceil((hi_y - lo_y) / GRID_STEP_M)) + 1, int(np.ceil((hi_x - lo_x) / GRID_STEP_M)) + 1)
        rows, cols = np.indices(self.shape)
        self.centres_g2 = np.array([lo_x, lo_y]) + GRID_STEP_M * np.column_stack([cols.ravel(), rows.ravel()])
        free_g = shapely.contains_xy(region, self.centres_g2[:, 0], self.centres_g2[:, 1])
        self.clearance_g = ndimage.distance_transform_edt(free_g.reshape(self.shape)).ravel() * GRID_STEP_M
        penalty_g = 1.0 + 0.3 / (0.05 + self.clearance_g)
        n_rows, n_cols = self.shape
        index_rc = np.arange(free_g.size).reshape(self.shape)
        sources, targets, weights = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            cols_a = slice(0, n_cols - dc) if dc >= 0 else slice(-dc, n_cols)
            cols_b = slice(dc, n_cols) if dc >= 0 else slice(0, n_cols + dc)
            a = index_rc[0:n_rows - dr, cols_a].ravel()
            b = index_rc[dr:n_rows, cols_b].ravel()
            ok = free_g[a] & free_g[b]
            sources.append(a[ok])
            targets.append(b[ok])
            weights.append(GRID_STEP_M * np.hypot(dr, dc) * 0.5 * (penalty_g[a[ok]] + penalty_g[b[ok]]))
        self._graph = sparse.coo_matrix((np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))),
                                        shape=(free_g.size, free_g.size)).tocsr()
        _, component_g = csgraph.connected_components(self._graph, directed=False)
        sizes = np.bincount(component_g[free_g])
        self.free_g = free_g & (component_g == np.argmax(sizes))

    def cell_of(self, points_k2: np.ndarray) -> np.ndarray:
        """(k,) index of the free grid cell nearest to each point."""
        free_index = np.flatnonzero(self.free_g)
        distance_kf = np.linalg.norm(points_k2[:, None] - self.centres_g2[free_index][None], axis=2)
        return free_index[np.argmin(distance_kf, axis=1)]

    def shortest_paths(self, cells_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Costs (k, g) and predecessors (k, g) of shortest paths from each of the cells."""
        return csgraph.dijkstra(self._graph, directed=False, indices=cells_k, return_predecessors=True)

    def route_m2(self, predecessors_g: np.ndarray, target_cell: int) -> np.ndarray:
        """(p, 2) cell centres from the source of `predecessors_g` to `target_cell`."""
        cells = [target_cell]
        while predecessors_g[cells[-1]] >= 0:
            cells.append(predecessors_g[cells[-1]])
        return self.centres_g2[np.array(cells[::-1])]


def _plan_tour(rng: np.random.Generator, candidates_c2: np.ndarray, visible_ces: np.ndarray,
               grid: _Grid) -> list[tuple[int, np.ndarray]]:
    """Viewpoints [(candidate index, exterior edges it is to scan)] that between them see every edge
    sample any candidate sees (greedy set cover, near-ties broken at random; stray samples that
    would need a viewpoint for fewer than MIN_NEW_SAMPLES are left out), in the cheapest visiting
    order from a random first one."""
    n_candidates, n_edges, _ = visible_ces.shape
    visible_cm = visible_ces.reshape(n_candidates, -1)
    uncovered_m = visible_cm.any(axis=0)
    chosen: list[tuple[int, np.ndarray]] = []
    while uncovered_m.any():
        gain_c = (visible_cm & uncovered_m).sum(axis=1)
        if chosen and gain_c.max() < MIN_NEW_SAMPLES:
            break
        c = int(rng.choice(np.flatnonzero(gain_c >= 0.9 * gain_c.max())))
        newly_es = (visible_cm[c] & uncovered_m).reshape(n_edges, -1)
        chosen.append((c, np.flatnonzero(newly_es.any(axis=1))))
        uncovered_m &= ~visible_cm[c]
    if len(chosen) == 1:
        return chosen
    cells = grid.cell_of(candidates_c2[[c for c, _ in chosen]])
    cost_kg, _ = grid.shortest_paths(cells)
    cost_kk = cost_kg[:, cells]
    first = int(rng.integers(len(chosen)))
    rest = [k for k in range(len(chosen)) if k != first]
    orders = [(first, *p) for p in itertools.permutations(rest)] if len(rest) <= 6 else [(first, *rest)]
    best = min(orders, key=lambda order: sum(cost_kk[a, b] for a, b in zip(order, order[1:])))
    return [chosen[k] for k in best]


def _sweep_rad(plan: FloorPlan, viewpoint_2: np.ndarray, edges: np.ndarray, hfov_rad: float) -> tuple[float, float]:
    """(start, end) yaw of a counter-clockwise sweep whose views span the given edges seen from the viewpoint."""
    polygon_n2 = plan.polygon_n2
    starts_e2 = polygon_n2[edges] - viewpoint_2
    ends_e2 = polygon_n2[(edges + 1) % len(polygon_n2)] - viewpoint_2
    a0_e = np.arctan2(starts_e2[:, 1], starts_e2[:, 0])
    span_e = np.mod(np.arctan2(ends_e2[:, 1], ends_e2[:, 0]) - a0_e, 2 * np.pi)
    span_e = np.where(span_e > np.pi, 0.0, span_e)        # an edge seen from behind contributes its start only
    order = np.argsort(np.mod(a0_e, 2 * np.pi))
    a0_e, span_e = np.mod(a0_e[order], 2 * np.pi), span_e[order]
    # largest angular gap between the end of one interval and the start of the next
    reach_e = a0_e + span_e
    covered_to_e = np.maximum.accumulate(reach_e)
    gaps_e = np.append(a0_e[1:], a0_e[0] + 2 * np.pi) - covered_to_e
    i = int(np.argmax(gaps_e))
    sweep_start = a0_e[(i + 1) % len(a0_e)] + (2 * np.pi if i + 1 == len(a0_e) else 0.0)
    sweep_end = covered_to_e[i] + 2 * np.pi
    if gaps_e[i] <= 0:                                     # the edges surround the viewpoint: a full turn
        sweep_end = sweep_start + 2 * np.pi
    margin = 0.35 * hfov_rad
    if sweep_end - sweep_start <= 2 * margin:
        middle = 0.5 * (sweep_start + sweep_end)
        return middle, middle
    return sweep_start + margin, sweep_end - margin


def _keyframes(plan: FloorPlan, rng: np.random.Generator, region: Polygon, grid: _Grid, candidates_c2: np.ndarray,
               visible_ce: np.ndarray, tour: list[tuple[int, np.ndarray]], style: MotionStyle, speed_mps: float,
               scan_rate_rad_s: float, hfov_rad: float, duration_s: float) -> tuple[np.ndarray, float]:
    """(k, 4) keyframes [t_s, x_m, y_m, yaw_rad] (yaw unwrapped) and the time the tour ends: scans at
    the tour's viewpoints linked by walks, then random extra viewpoints until `duration_s` is filled."""
    keys: list[list[float]] = []
    stops = list(tour)
    tour_s = None
    while True:
        for c, edges in stops:
            viewpoint_2 = candidates_c2[c]
            start_rad, end_rad = _sweep_rad(plan, viewpoint_2, edges, hfov_rad)
            if rng.random() < 0.5:                         # sweep clockwise instead
                start_rad, end_rad = end_rad, start_rad
            if keys:
                route_m2 = _route(grid, np.array(keys[-1][1:3]), viewpoint_2)
                if style.snap_turns:
                    _walk_facing_ahead(keys, route_m2, start_rad, speed_mps)
                else:
                    _walk(keys, route_m2, start_rad, speed_mps, scan_rate_rad_s)
            else:
                keys.append([0.0, *viewpoint_2, start_rad])
            drift_a2, drift_b2 = _drift(rng, region, viewpoint_2, style.drift_m)
            yaw_rad = keys[-1][3]
            keys.append([keys[-1][0] + max(np.linalg.norm(drift_a2 - viewpoint_2) / speed_mps, 0.5), *drift_a2,
                         yaw_rad])
            sweep_rad = end_rad - start_rad
            scan_s = max(abs(sweep_rad) / scan_rate_rad_s, np.linalg.norm(drift_b2 - drift_a2) / (0.5 * speed_mps), 1.0)
            keys.append([keys[-1][0] + scan_s, *drift_b2, yaw_rad + sweep_rad])
        tour_s = keys[-1][0] if tour_s is None else tour_s
        if keys[-1][0] >= duration_s:
            return np.array(keys), tour_s
        # spare time: visit a random viewpoint and scan every wall it sees
        c = int(rng.integers(len(candidates_c2)))
        stops = [(c, np.flatnonzero(visible_ce[c]))] if visible_ce[c].any() else []
        if not stops:
            keys.append([keys[-1][0] + 1.0, *keys[-1][1:]])


def _nearest_turn(current_rad: float, target_rad: float) -> float:
    """The angle equal to target_rad modulo 2 pi that is nearest to current_rad."""
    return current_rad + (target_rad - current_rad + np.pi) % (2 * np.pi) - np.pi


def _route(grid: _Grid, from_2: np.ndarray, to_2: np.ndarray) -> np.ndarray:
    """(p, 2) path from one point to another along the grid, ends included."""
    cells = grid.cell_of(np.array([from_2, to_2]))
    _, predecessors = grid.shortest_paths(cells[:1])
    return np.vstack([from_2, grid.route_m2(predecessors[0], int(cells[1])), to_2])


def _walk(keys: list[list[float]], route_m2: np.ndarray, yaw_target_rad: float, speed_mps: float,
          turn_rate_rad_s: float) -> None:
    """Append keyframes walking along the route while turning from the last yaw to the target yaw."""
    step_m = np.linalg.norm(np.diff(route_m2, axis=0), axis=1)
    length_m = float(step_m.sum())
    t0, yaw0 = keys[-1][0], keys[-1][3]
    yaw1 = _nearest_turn(yaw0, yaw_target_rad)
    duration_s = max(length_m / speed_mps, abs(yaw1 - yaw0) / turn_rate_rad_s, 0.5)
    fraction_p = np.concatenate([[0.0], np.cumsum(step_m)]) / max(length_m, 1e-9)
    for fraction, point_2 in zip(fraction_p[1:], route_m2[1:]):
        keys.append([t0 + fraction * duration_s, *point_2, yaw0 + fraction * (yaw1 - yaw0)])
    if length_m < 1e-9:
        keys.append([t0 + duration_s, *route_m2[-1], yaw1])


def _walk_facing_ahead(keys: list[list[float]], route_m2: np.ndarray, yaw_target_rad: float,
                       speed_mps: float) -> None:
    """Append keyframes walking the (simplified) route facing the way of travel: a snap turn
    (SNAP_TURN_S per 90 degrees) at its start and at each corner, and one to the target yaw at its end."""
    route_m2 = np.asarray(LineString(route_m2).simplify(0.15).coords) if len(route_m2) > 1 else route_m2
    for a_2, b_2 in zip(route_m2[:-1], route_m2[1:]):
        length_m = float(np.linalg.norm(b_2 - a_2))
        if length_m < 1e-6:
            continue
        _snap_turn(keys, float(np.arctan2(*(b_2 - a_2)[::-1])))
        keys.append([keys[-1][0] + length_m / speed_mps, *b_2, keys[-1][3]])
    _snap_turn(keys, yaw_target_rad)


def _snap_turn(keys: list[list[float]], yaw_target_rad: float) -> None:
    t0, yaw0 = keys[-1][0], keys[-1][3]
    yaw1 = _nearest_turn(yaw0, yaw_target_rad)
    if abs(yaw1 - yaw0) > 1e-6:
        keys.append([t0 + SNAP_TURN_S * max(abs(yaw1 - yaw0) / (np.pi / 2), 0.5), *keys[-1][1:3], yaw1])


def _drift(rng: np.random.Generator, region: Polygon, centre_2: np.ndarray, drift_m: float) -> tuple[np.ndarray, ...]:
    """Two points about `drift_m` apart through the viewpoint, shortened until both are walkable."""
    angle = rng.uniform(0, 2 * np.pi)
    offset_2 = 0.5 * drift_m * np.array([np.cos(angle), np.sin(angle)])
    for shrink in (1.0, 0.5, 0.25, 0.0):
        a_2, b_2 = centre_2 - shrink * offset_2, centre_2 + shrink * offset_2
        if segments_within(region, a_2[None], b_2[None])[0]:
            return a_2, b_2
    return centre_2, centre_2
