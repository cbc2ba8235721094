"""Room perimeter from wall points: band, alpha culling, wall clustering, closed polygon.

`estimate_perimeter(points_n3, config, rng)` is the back half of DeepPerimeter, free of ROS.
Input points are in `map` (z up, metres), e.g. the wall-labelled points of a TSDF fusion.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from ..config import setting
from ..errors import ConfigError, InputError
from ..types import PerimeterEstimate
from .bounding import bound_to_observations
from .clustering import make_clusterer
from .culling import alpha_cull, subsample_exactly
from .lines import angle_between_rad
from .polygon import TOUR_MODES, edge_supports, merge_consecutive, polygon_from_walls, straighten, wall_tour
from .viewpoints import enclose_viewpoints, thin_viewpoints
from .walls import ORIENTATION_MODES, Wall, drop_stubs, merge_overlapping, snap_walls, walls_from_labels


@dataclass(frozen=True)
class PerimeterConfig:
    """Parameters of the perimeter stage (metres, degrees where named so).

    z_min_m / z_max_m: wall band kept, relative to the floor (the 1st percentile of z).
    voxel_m: 2D grid of the culling's downsampling. alpha_per_m: triangles with a circumradius
    above 1/alpha are dropped; alpha_fine_per_m: the outside then grows into the room's bays
    through triangles with a circumradius above 1/alpha_fine (None: the paper's single scale,
    which also culls the walls of notches narrower than 2/alpha). d_cull_m: points farther from
    the outer contour are dropped.
    n_points: culled points kept (exactly). use_culling: False skips culling (ablation).
    n_trials: clustering trials, each on its own random subsample of n_points of the culled points;
    the polygon that agrees best with the others (largest mean IoU; of equals, the fewest corners)
    is returned, so that one unlucky subsample of a sparse, noisy cloud does not decide the room (1:
    one trial, the paper).
    clusterer / clusterer_params: name in the clusterer registry and its keyword parameters.
    theta_merge_deg / e_merge_m: the paper's merge test. shadow_m: a parallel overlapping wall
    closer than this to a larger one is a face in front of it and is dropped.
    stub_touch_m / stub_margin_m: a wall with an end within stub_touch_m of another wall's line,
    more than stub_margin_m inside that wall's extent, is a partition stub or furniture side and
    is dropped.
    trim_m: points farther than this from a wall line are left out of its refit.
    tour_through: 'endpoints' or 'medians' (the paper), see polygon.wall_tour.
    orientation: 'auto', 'manhattan', 'common_angles' or 'free'; auto_snap_min_deg /
    auto_snap_deg: the auto mode snaps a wall whose fitted angle is within 3 sigma (its standard
    error) of a snapping angle, that tolerance clipped to [auto_snap_min_deg, auto_snap_deg].
    parallel_deg: consecutive walls closer to parallel are joined by an orthogonal segment.
    support_band_m: distance of the points counted as support of a polygon edge.
    straight_deg: a corner where the outline turns by less than this, lying within support_band_m
    of the line through its neighbours, is no corner and is dropped (polygon.straighten; 0: off).
    viewpoint_clearance_m: with viewpoints (camera centres) given, every weak edge (inferred, or
    covered by its points over less than weak_edge_cover of its length), and every edge with at
    least min_views_beyond_wall viewpoints (10 cm cells) outside beyond it, is moved out until the
    viewpoints nearest to it are this far inside (viewpoints.py; 0: off).
    furniture_top_m: a wall cluster whose points stay below this height above the floor (their 95th
    percentile) is furniture standing in the room (a desk, a low cabinet, a counter's front), not a
    wall, and is left out; walls rise above it wherever a camera higher than furniture_top_m +
    FURNITURE_MARGIN_M saw them. The test is skipped when the cameras stood lower (a robot's
    camera sees only the foot of a near wall) and when no cluster of the cloud rises above
    furniture_top_m + FURNITURE_MARGIN_M (a cloud cut to a low band). 0: off.
    open_beyond_m / open_margin_m: an outline part beyond the walls' observed extents that strays
    farther than open_beyond_m from every wall point and viewpoint opens the room: the outline is
    cut back to open_margin_m beyond the observations and closed by open edges (bounding.py;
    open_beyond_m 0: always closed).
    """

    z_min_m: float = setting(0.1, 'bottom of the wall band above the floor (m)', (0.0, 5.0))
    z_max_m: float = setting(2.5, 'top of the wall band above the floor (m)', (0.0, 10.0))
    voxel_m: float = setting(0.03, '2D grid of the culling downsampling (m)', (0.005, 0.5))
    alpha_per_m: float = setting(0.5,
                                 'alpha of the alpha shape: triangles with circumradius > 1/alpha dropped (1/m)',
                                 (0.01, 10.0))
    alpha_fine_per_m: float | None = setting(1.5,
                                             'second, finer alpha letting the outside into bays and notches (1/m; '
                                             '0: off, the paper)',
                                             (0.0, 20.0))
    d_cull_m: float = setting(0.5, 'points farther than this from the outer contour are culled (m)', (0.01, 5.0))
    n_points: int = setting(1280, 'points kept after culling (exactly)', (16, 100000))
    n_trials: int = setting(9, 'clustering trials on different subsamples; the most agreed polygon wins', (1, 50))
    use_culling: bool = setting(True, 'alpha-shape culling of internal walls on/off')
    clusterer: str = setting('ransac', 'wall clusterer: ransac or clusternet')
    clusterer_params: tuple[tuple[str, object], ...] = ()
    theta_merge_deg: float = setting(30.0, 'merge walls whose normals differ by less than this (deg)', (0.1, 89.9))
    e_merge_m: float = setting(0.3, 'merge walls whose point-to-line error is below this (m)', (0.01, 2.0))
    shadow_m: float = setting(0.8,
                              'a parallel overlapping wall closer than this to a larger one is dropped (m)',
                              (0.0, 3.0))
    stub_touch_m: float = setting(0.2, 'a wall ending within this of the middle of another is a stub (m)', (0.0, 2.0))
    stub_margin_m: float = setting(0.3, "how far from the other wall's ends such a stub must end (m)", (0.0, 2.0))
    trim_m: float = setting(0.1,
                            'points farther than this from a wall line are left out of its refit (m)', (0.01, 1.0))
    tour_through: str = setting('endpoints',
                                'wall tour through wall endpoints or through cluster medians (the paper)',
                                choices=TOUR_MODES)
    orientation: str = setting('auto', 'auto, manhattan, common_angles or free', choices=ORIENTATION_MODES)
    auto_snap_min_deg: float = setting(1.0,
                                       'auto mode always snaps walls this close to a snapping angle (deg)',
                                       (0.0, 45.0))
    auto_snap_deg: float = setting(5.0, 'auto mode snaps walls this close to a snapping angle (deg)', (0.0, 45.0))
    parallel_deg: float = setting(10.0,
                                  'consecutive walls closer to parallel get an orthogonal joint (deg)', (0.0, 44.9))
    support_band_m: float = setting(0.15, 'distance of the points counted as support of an edge (m)', (0.01, 1.0))
    straight_deg: float = setting(20.0,
                                  'a corner turning by less than this, within support_band_m of the line through '
                                  'its neighbours, is dropped (deg; 0: off)',
                                  (0.0, 89.9))
    viewpoint_clearance_m: float = setting(0.3,
                                           'weak edges move out until the camera centres are this far inside (m; '
                                           '0: off)',
                                           (0.0, 3.0))
    weak_edge_cover: float = setting(0.5,
                                     'an edge covered by its points over less than this fraction of its length is '
                                     'weak',
                                     (0.0, 1.0))
    min_views_beyond_wall: int = setting(10,
                                         'a measured edge moves too with this many 10 cm viewpoint cells beyond it '
                                         '(0: never)',
                                         (0, 100000))
    furniture_top_m: float = setting(1.0,
                                     'a wall cluster whose points stay below this height above the floor is '
                                     'furniture, where the cameras stood higher (m; 0: off)',
                                     (0.0, 5.0))
    open_beyond_m: float = setting(1.0,
                                   'an outline part farther than this from every wall point and camera position '
                                   'opens the room (m; 0: always closed)',
                                   (0.0, 20.0))
    open_margin_m: float = setting(0.4,
                                   "an open room's outline is cut back to this distance from the observations (m)",
                                   (0.01, 5.0))

    def __post_init__(self) -> None:
        if self.alpha_fine_per_m == 0:      # 0: off, as None (a parameter cannot be None)
            object.__setattr__(self, 'alpha_fine_per_m', None)
        if not self.z_max_m > self.z_min_m:
            raise ConfigError(f'wall band z_min_m={self.z_min_m} .. z_max_m={self.z_max_m} is empty: '
                              'give z_max_m > z_min_m (metres above the floor)')
        positive = {name: getattr(self, name) for name in
                    ('voxel_m', 'alpha_per_m', 'd_cull_m', 'n_points', 'n_trials', 'e_merge_m', 'trim_m',
                     'support_band_m')}
        bad = {k: v for k, v in positive.items() if not v > 0}
        if bad:
            raise ConfigError(f'perimeter parameters must be positive: {bad}')
        if not self.furniture_top_m >= 0:
            raise ConfigError(f'furniture_top_m={self.furniture_top_m} must be >= 0 (0: off)')
        if not (self.open_beyond_m >= 0 and 0 < self.open_margin_m <= max(self.open_beyond_m, self.open_margin_m)):
            raise ConfigError(f'open_beyond_m={self.open_beyond_m} must be >= 0 (0: off) and open_margin_m='
                              f'{self.open_margin_m} > 0')
        if not (self.viewpoint_clearance_m >= 0 and 0 <= self.weak_edge_cover <= 1 and self.min_views_beyond_wall >= 0):
            raise ConfigError(f'viewpoint_clearance_m={self.viewpoint_clearance_m} and min_views_beyond_wall='
                              f'{self.min_views_beyond_wall} must be >= 0 (0: off), weak_edge_cover='
                              f'{self.weak_edge_cover} within 0..1')
        if self.alpha_fine_per_m is not None and not self.alpha_fine_per_m >= self.alpha_per_m:
            raise ConfigError(f'alpha_fine_per_m={self.alpha_fine_per_m} must be >= alpha_per_m='
                              f'{self.alpha_per_m} (a finer scale), or None for the single-scale alpha shape')
        angles_ok = (0 < self.theta_merge_deg < 90 and 0 <= self.parallel_deg < 45 and 0 <= self.straight_deg < 90
                     and 0 <= self.auto_snap_min_deg <= self.auto_snap_deg)
        if not angles_ok:
            raise ConfigError(f'angles out of range: theta_merge_deg={self.theta_merge_deg} (0..90), '
                              f'parallel_deg={self.parallel_deg} (0..45), straight_deg={self.straight_deg} (0..90), '
                              f'0 <= auto_snap_min_deg='
                              f'{self.auto_snap_min_deg} <= auto_snap_deg={self.auto_snap_deg}')
        if self.tour_through not in TOUR_MODES:
            raise ConfigError(f'unknown tour mode {self.tour_through!r}; use one of {", ".join(TOUR_MODES)}')
        if self.orientation not in ORIENTATION_MODES:
            raise ConfigError(f'unknown orientation mode {self.orientation!r}; '
                              f'use one of {", ".join(ORIENTATION_MODES)}')


FURNITURE_MARGIN_M = 0.2       # see PerimeterConfig.furniture_top_m
AGREEMENT_TIE = 0.005          # mean IoUs this close are equal agreement (see _most_agreeing)


def _band_heights(points_n3: np.ndarray, z_min_m: float, z_max_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(the finite points (m, 3) whose height above the floor is in [z_min_m, z_max_m], their
    heights (m,) above the floor, the floor z); the floor is the 1st percentile of z (robust to a
    few points below it)."""
    points_n3 = np.asarray(points_n3, dtype=np.float64)
    if points_n3.ndim != 2 or points_n3.shape[1] != 3:
        raise InputError(f'wall points must have shape (n, 3), got {points_n3.shape}')
    points_n3 = points_n3[np.isfinite(points_n3).all(axis=1)]
    if len(points_n3) == 0:
        raise InputError('no finite wall point: the cloud is empty')
    floor_z = float(np.percentile(points_n3[:, 2], 1.0))
    height_n = points_n3[:, 2] - floor_z
    in_band_n = (height_n >= z_min_m) & (height_n <= z_max_m)
    return points_n3[in_band_n], height_n[in_band_n], floor_z


def wall_band(points_n3: np.ndarray, z_min_m: float, z_max_m: float) -> np.ndarray:
    """The finite points (m, 3) whose height above the floor is in [z_min_m, z_max_m]; the floor
    is the 1st percentile of z (robust to a few points below it)."""
    return _band_heights(points_n3, z_min_m, z_max_m)[0]


def without_furniture(labels_k: np.ndarray, heights_k: np.ndarray, top_m: float) -> np.ndarray:
    """Cluster labels (k,) with every cluster whose heights above the floor (k,) stay below top_m
    (95th percentile) set to -1 (noise), when some cluster rises above top_m + FURNITURE_MARGIN_M
    (PerimeterConfig.furniture_top_m); the labels unchanged otherwise."""
    clusters = np.unique(labels_k[labels_k >= 0])
    if top_m <= 0 or len(clusters) == 0:
        return labels_k
    tops = np.array([np.percentile(heights_k[labels_k == c], 95) for c in clusters])
    if tops.max() < top_m + FURNITURE_MARGIN_M:
        return labels_k
    return np.where(np.isin(labels_k, clusters[tops < top_m]), -1, labels_k)


def _distinct_directions(angles_rad: list[float], tolerance_rad: float) -> int:
    distinct: list[float] = []
    for angle in angles_rad:
        if all(angle_between_rad(angle, d) > tolerance_rad for d in distinct):
            distinct.append(angle)
    return len(distinct)


def split_viewpoints(viewpoints_n3: np.ndarray | None) -> tuple[np.ndarray | None, float | None]:
    """(XY (v, 2), the median z) of camera centres (v, 3) in `map`, as estimate_perimeter takes
    them; (None, None) for none."""
    if viewpoints_n3 is None or len(viewpoints_n3) == 0:
        return None, None
    viewpoints_n3 = np.asarray(viewpoints_n3, dtype=np.float64)
    if viewpoints_n3.ndim != 2 or viewpoints_n3.shape[1] != 3:
        raise InputError(f'viewpoints must have shape (v, 3), got {viewpoints_n3.shape}')
    return viewpoints_n3[:, :2], float(np.median(viewpoints_n3[:, 2]))


def culled_candidates(points_n3: np.ndarray, config: PerimeterConfig,
                      visible: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(XY (m, 2) metres of the wall band, indices into them of the points alpha culling keeps; all
    of them when `visible`: see estimate_perimeter)."""
    band_n2, candidates_m, _, _ = _culled_band(points_n3, config, visible)
    return band_n2, candidates_m


def _culled_band(points_n3: np.ndarray, config: PerimeterConfig,
                 visible: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """culled_candidates' two arrays, then the band's heights above the floor (m,) and the floor z."""
    band_n3, heights_m, floor_z = _band_heights(points_n3, config.z_min_m, config.z_max_m)
    if len(band_n3) < 3:
        raise InputError(f'only {len(band_n3)} wall points between {config.z_min_m} and {config.z_max_m} m above '
                         'the floor: record more of the walls or widen the band (z_min_m / z_max_m)')
    band_n2 = band_n3[:, :2]
    candidates_m = np.arange(len(band_n2))
    if config.use_culling and not visible:
        culled = alpha_cull(band_n2, alpha_per_m=config.alpha_per_m, d_cull_m=config.d_cull_m,
                            voxel_m=config.voxel_m, alpha_fine_per_m=config.alpha_fine_per_m)
        candidates_m = np.flatnonzero(culled.keep_mask_n)
    return band_n2, candidates_m, heights_m, floor_z


def _most_agreeing(polygons: list[np.ndarray]) -> int:
    """Index of the polygon (n, 2) that agrees best with the others (the largest mean IoU with
    them); of those within AGREEMENT_TIE of the best, the best agreeing of those with the fewest
    corners: trials that agree equally well are equally supported, and the simpler outline does
    not invent a corner out of one subsample's noise."""
    if len(polygons) == 1:
        return 0
    shapes = [Polygon(p) for p in polygons]
    agreement = np.zeros(len(shapes))
    for i in range(len(shapes)):        # each pair once: IoU is symmetric
        for j in range(i + 1, len(shapes)):
            iou = shapes[i].intersection(shapes[j]).area / shapes[i].union(shapes[j]).area
            agreement[i] += iou
            agreement[j] += iou
    agreement /= len(shapes) - 1
    tied = np.flatnonzero(agreement >= agreement.max() - AGREEMENT_TIE)
    corners = np.array([len(polygons[i]) for i in tied])
    simplest = tied[corners == corners.min()]
    return int(simplest[np.argmax(agreement[simplest])])


def room_walls(points_k2: np.ndarray, labels_k: np.ndarray, config: PerimeterConfig) -> list[Wall]:
    """The exterior walls in order around the room, snapped: clusters fitted, overlapping ones
    merged or dropped, stubs dropped, toured, tour neighbours merged, orientation snapped.
    Raises InputError when fewer than three walls in two directions remain."""
    theta_merge_rad = np.deg2rad(config.theta_merge_deg)
    walls = walls_from_labels(points_k2, labels_k, config.trim_m)
    walls = merge_overlapping(walls, theta_merge_rad=theta_merge_rad, e_merge_m=config.e_merge_m,
                              shadow_m=config.shadow_m, trim_m=config.trim_m)
    walls = drop_stubs(walls, theta_merge_rad=theta_merge_rad, touch_m=config.stub_touch_m,
                       margin_m=config.stub_margin_m)
    n_directions = _distinct_directions([w.line.angle_rad for w in walls], theta_merge_rad)
    if len(walls) < 3 or n_directions < 2:
        raise InputError(f'found {len(walls)} wall(s) in {n_directions} direction(s): a closed perimeter needs '
                         'at least three walls in two directions (the points are on one line or one wall '
                         'only; record more of the room)')
    walls = [walls[i] for i in wall_tour(walls, config.tour_through)]
    walls = merge_consecutive(walls, theta_merge_rad=theta_merge_rad, e_merge_m=config.e_merge_m,
                              trim_m=config.trim_m)
    return snap_walls(walls, mode=config.orientation,
                      auto_snap_rad=(np.deg2rad(config.auto_snap_min_deg), np.deg2rad(config.auto_snap_deg)),
                      trim_m=config.trim_m)


def estimate_perimeter(points_n3: np.ndarray, config: PerimeterConfig = PerimeterConfig(),
                       rng: np.random.Generator | None = None,
                       viewpoints_n2: np.ndarray | None = None, visible: bool = False,
                       camera_z_m: float | None = None) -> PerimeterEstimate:
    """Closed counter-clockwise room polygon (metres, `map`) with per-wall support.

    points_n3: wall points in `map` (z up, metres); non-finite rows are ignored.
    viewpoints_n2: optional XY (m, 2) of the camera centres that saw the walls (fused frames); the
    room contains them (config.viewpoint_clearance_m), which places walls the points miss.
    camera_z_m: the cameras' typical height in `map` z (the median of the viewpoints'), when known:
    the furniture test (config.furniture_top_m) is made only where they stood above the furniture
    it looks for; without it the cloud is taken to sample the walls over their height.
    visible: every point was seen from a viewpoint unhidden by nearer walls (the RGB-only floor
    scan's walls, core.fusion.floor_scan.visible_from): no interior wall or furniture face stands
    in front of another wall in such a cloud, and alpha culling would only drop the parts of the
    room seen through a narrow gap (an arm seen from one spot), so it is skipped.
    rng: randomness of subsampling and RANSAC (default: seeded, so results are repeatable).
    timings_ms holds the wall-clock time of 'culling' (band included), 'clustering', 'polygon'
    (the last two summed over config.n_trials).
    walls[i].n_points counts the culled, subsampled points (config.n_points in all) within
    support_band_m of edge i; measured is False for edges the polygon inferred (joints of
    parallel walls).
    Raises InputError when the points are not enough evidence for a polygon.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    timings_ms = {}
    if viewpoints_n2 is not None and config.viewpoint_clearance_m > 0:
        viewpoints_n2 = thin_viewpoints(viewpoints_n2)
    else:
        viewpoints_n2 = None

    start = time.perf_counter()
    band_n2, candidates_m, heights_m, floor_z = _culled_band(points_n3, config, visible)
    timings_ms['culling'] = (time.perf_counter() - start) * 1e3
    furniture_top_m = config.furniture_top_m
    if camera_z_m is not None and not camera_z_m - floor_z >= furniture_top_m + FURNITURE_MARGIN_M:
        furniture_top_m = 0.0       # cameras this low see only the foot of a near wall

    clusterer = make_clusterer(config.clusterer, **dict(config.clusterer_params))
    timings_ms['clustering'] = timings_ms['polygon'] = 0.0
    trials, refusal = [], None
    for _ in range(config.n_trials):
        start = time.perf_counter()
        sample_k = subsample_exactly(candidates_m, config.n_points, rng)
        points_k2 = band_n2[sample_k]
        labels_k = without_furniture(clusterer.cluster(points_k2, rng), heights_m[sample_k], furniture_top_m)
        timings_ms['clustering'] += (time.perf_counter() - start) * 1e3

        start = time.perf_counter()
        try:
            walls = room_walls(points_k2, labels_k, config)
            polygon_n2, supports = polygon_from_walls(walls, points_k2, parallel_rad=np.deg2rad(config.parallel_deg),
                                                      support_band_m=config.support_band_m)
            if viewpoints_n2 is not None:
                polygon_n2, supports = enclose_viewpoints(
                    polygon_n2, supports, viewpoints_n2, points_k2, clearance_m=config.viewpoint_clearance_m,
                    min_cover=config.weak_edge_cover, support_band_m=config.support_band_m,
                    min_views_beyond_wall=int(config.min_views_beyond_wall))
            if config.straight_deg > 0:
                straight_n2, measured_n = straighten(polygon_n2, np.array([s.measured for s in supports]),
                                                     config.support_band_m, np.deg2rad(config.straight_deg))
                # only when a corner went, and never letting the outline cross
                if len(straight_n2) < len(polygon_n2) and Polygon(straight_n2).is_valid:
                    polygon_n2 = straight_n2
                    supports = edge_supports(polygon_n2, measured_n, points_k2, config.support_band_m)
            trials.append((polygon_n2, supports, points_k2))
        except InputError as err:
            refusal = refusal or err
        timings_ms['polygon'] += (time.perf_counter() - start) * 1e3
    if not trials:
        raise refusal
    polygon_n2, supports, points_k2 = trials[_most_agreeing([polygon for polygon, _, _ in trials])]
    polygon_n2, supports, _ = bound_to_observations(polygon_n2, supports, points_k2, viewpoints_n2,
                                                    open_beyond_m=config.open_beyond_m,
                                                    margin_m=config.open_margin_m,
                                                    support_band_m=config.support_band_m)
    return PerimeterEstimate(polygon_n2=polygon_n2, walls=supports, timings_ms=timings_ms)
