"""Alpha-shape culling of wall points (DeepPerimeter supplementary, "alpha culling").

The wall points are projected on the XY plane of `map` and voxel-downsampled on a 2D grid;
the occupied cells, grown by one cell so that one-cell-thin walls stay solid, are triangulated
(Delaunay). Triangles with a circumradius above 1/alpha are dropped; the boundary edges between
the kept triangles and the *outside* of the room (the dropped triangles connected to the convex
hull) form the outer contour; optionally (alpha_fine) the outside also grows into the bays that
the coarse shape fills, so that reflex corners and the notch of a U room are not culled.
Interior walls, free-standing partitions and furniture faces lie inside that contour (on the
boundary of a hole, or inside the kept area) and every point farther than `d_cull_m` from the
contour is dropped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..errors import ConfigError, InputError

_DENSE_GRID_MAX_CELLS = 1 << 24


@dataclass(frozen=True)
class CullResult:
    """Outcome of alpha culling.

    keep_mask_n: bool per input point, True where the point is within d_cull of the contour.
    contour_m2: dense samples (metres, XY of `map`) of the outer alpha-shape boundary.
    """

    keep_mask_n: np.ndarray
    contour_m2: np.ndarray


def voxel_downsample_2d(points_n2: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids of the occupied cells of a `voxel_m` grid.

    Returns (centroids_k2 in metres, cell_of_point_n: index into centroids for each point).
    """
    if voxel_m <= 0:
        raise ConfigError(f'voxel size must be positive, got {voxel_m} m')
    cells_n2 = np.floor(points_n2 / voxel_m).astype(np.int64)
    cells_n2 -= cells_n2.min(axis=0)
    n_rows = int(cells_n2[:, 1].max()) + 1
    key_n = cells_n2[:, 0] * n_rows + cells_n2[:, 1]
    if int(key_n.max()) < _DENSE_GRID_MAX_CELLS:     # O(n) counting on a dense grid
        occupied_g = np.bincount(key_n) > 0
        cell_of_point_n = (np.cumsum(occupied_g) - 1)[key_n]
    else:                                            # a huge extent: sort instead
        _, cell_of_point_n = np.unique(key_n, return_inverse=True)
    count_k = np.bincount(cell_of_point_n)
    centroids_k2 = np.stack([np.bincount(cell_of_point_n, weights=points_n2[:, i]) for i in range(2)], axis=1)
    return centroids_k2 / count_k[:, None], cell_of_point_n


def dilated_cell_centres(centroids_k2: np.ndarray, voxel_m: float) -> np.ndarray:
    """Centres (metres) of the occupied `voxel_m` cells and their 8 neighbours, each moved by a
    fixed pseudo-random jitter of at most 0.1 cell.

    A wall a single cell thick (TSDF surfaces are) triangulates into slivers whose circumradius
    is huge, so the alpha test would drop the wall itself and let the outside flood in through
    it; three cells on a regular grid give triangles of circumradius about voxel_m / sqrt(2), a
    solid band that holds the outside back. The jitter (a function of the cell alone) breaks the
    grid's four-point circles, which otherwise slow Qhull down several times.
    """
    cells_k2 = np.floor(centroids_k2 / voxel_m).astype(np.int64)
    origin_2 = cells_k2.min(axis=0) - 1
    cells_k2 -= origin_2
    n_rows = int(cells_k2[:, 1].max()) + 2
    offsets_92 = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1]), axis=-1).reshape(-1, 2)
    grown_m2 = cells_k2[:, None, :] + offsets_92[None]
    key_m = (grown_m2[..., 0] * n_rows + grown_m2[..., 1]).ravel()
    if int(key_m.max()) < _DENSE_GRID_MAX_CELLS:
        occupied_g = np.zeros(int(key_m.max()) + 1, dtype=bool)
        occupied_g[key_m] = True
        key_g = np.flatnonzero(occupied_g)
    else:
        key_g = np.unique(key_m)
    # Weyl sequences of the cell key: deterministic, well spread, independent of the other cells.
    jitter_g2 = 0.2 * (np.column_stack([(key_g * 0.6180339887) % 1.0, (key_g * 0.7548776662) % 1.0]) - 0.5)
    centres_g2 = np.column_stack([key_g // n_rows, key_g % n_rows]) + origin_2 + 0.5 + jitter_g2
    return centres_g2 * voxel_m


def circumradii_m(vertices_k2: np.ndarray, simplices_t3: np.ndarray) -> np.ndarray:
    """Circumradius in metres of each triangle (inf for degenerate ones)."""
    a_t2, b_t2, c_t2 = (vertices_k2[simplices_t3[:, i]] for i in range(3))
    ab, bc, ca = (np.linalg.norm(u - v, axis=1) for u, v in ((a_t2, b_t2), (b_t2, c_t2), (c_t2, a_t2)))
    e1, e2 = b_t2 - a_t2, c_t2 - a_t2
    twice_area = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    with np.errstate(divide='ignore', invalid='ignore'):
        radius_t = ab * bc * ca / (2.0 * twice_area)
    return np.where(twice_area > 0, radius_t, np.inf)


def _adjacency(neighbors_t3: np.ndarray, member_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the pairs of adjacent triangles that are both members."""
    rows, cols = [], []
    for k in range(3):
        nb_t = neighbors_t3[:, k]
        both = member_t & (nb_t >= 0)
        both[both] = member_t[nb_t[both]]
        rows.append(np.flatnonzero(both))
        cols.append(nb_t[both])
    return np.concatenate(rows), np.concatenate(cols)


def _flood(neighbors_t3: np.ndarray, passable_t: np.ndarray, seed_t: np.ndarray) -> np.ndarray:
    """Passable triangles connected, through passable triangles, to a passable seed."""
    n_tri = len(neighbors_t3)
    r, c = _adjacency(neighbors_t3, passable_t)
    seeds = np.flatnonzero(passable_t & seed_t)
    r = np.concatenate([r, seeds])
    c = np.concatenate([c, np.full(len(seeds), n_tri)])
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(n_tri + 1, n_tri + 1))
    _, label = connected_components(graph, directed=False)
    return passable_t & (label[:n_tri] == label[n_tri])


MIN_COMPONENT_FRACTION = 0.3   # a solid component with this share of the longest outer boundary is room


def _main_solid_components(neighbors_t3: np.ndarray, solid_t: np.ndarray,
                           exterior_len_t: np.ndarray) -> np.ndarray:
    """Solid triangles of the connected solid components whose outer boundary is at least
    MIN_COMPONENT_FRACTION of the longest one's.

    Isolated blobs outside the room (reflections, points seen through windows) form their own
    small components and would otherwise keep their own contour. A room seen in parts (an arm
    whose connecting walls were never seen) is several large components, all kept: with the
    longest only, synthetic RGB-only T room 5001 lost its whole stem (7,000 of 29,000 points).
    """
    r, c = _adjacency(neighbors_t3, solid_t)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(len(solid_t), len(solid_t)))
    _, label_t = connected_components(graph, directed=False)
    length_per_label = np.bincount(label_t[solid_t], weights=exterior_len_t[solid_t])
    main_labels = np.flatnonzero(length_per_label >= MIN_COMPONENT_FRACTION * length_per_label.max())
    return solid_t & np.isin(label_t, main_labels)


def outer_alpha_contour(vertices_k2: np.ndarray, alpha_per_m: float, step_m: float,
                        alpha_fine_per_m: float | None = None) -> np.ndarray:
    """Dense samples (spacing <= step_m, metres) of the outer boundary of the alpha shape.

    The outside is the set of dropped triangles (circumradius > 1/alpha) connected to the convex
    hull: gaps narrower than about 2/alpha (doors, unseen parts) do not let it in. When
    `alpha_fine_per_m` > alpha, the outside then grows into the bays that the coarse shape
    filled (reflex corners, the notch of a U) through triangles with a circumradius above
    1/alpha_fine, never into a hole that the coarse shape encloses (the room's interior).
    Raises InputError when the points are collinear or no triangle passes the alpha test.
    """
    if alpha_per_m <= 0 or (alpha_fine_per_m is not None and alpha_fine_per_m < alpha_per_m):
        raise ConfigError(f'alpha must be positive (1/m) and alpha_fine >= alpha, got alpha={alpha_per_m}, '
                          f'alpha_fine={alpha_fine_per_m}')
    if len(vertices_k2) < 3:
        raise InputError(f'only {len(vertices_k2)} occupied 2D cells: not enough wall points for a '
                         'perimeter (record more of the walls or lower the voxel size)')
    try:
        tri = Delaunay(vertices_k2)
    except QhullError as err:
        raise InputError('the wall points are all on one line: a perimeter needs at least two '
                         'non-parallel walls (record more of the room)') from err
    simplices_t3, neighbors_t3 = tri.simplices, tri.neighbors
    radius_t = circumradii_m(vertices_k2, simplices_t3)
    dropped_t = radius_t > 1.0 / alpha_per_m
    if dropped_t.all():
        raise InputError(f'no Delaunay triangle has a circumradius below 1/alpha = {1.0 / alpha_per_m:.2f} m: '
                         'the wall points are too sparse for this alpha (lower alpha)')
    on_hull_t = (neighbors_t3 < 0).any(axis=1)
    outside_t = _flood(neighbors_t3, dropped_t, on_hull_t)
    if alpha_fine_per_m is not None:
        hole_t = dropped_t & ~outside_t
        outside_t = _flood(neighbors_t3, (radius_t > 1.0 / alpha_fine_per_m) & ~hole_t, outside_t)

    # Edge k of a triangle is opposite vertex k; its neighbour across it is neighbors[:, k].
    solid_t = ~outside_t
    starts, ends, owner = [], [], []
    for k in range(3):
        nb_t = neighbors_t3[:, k]
        across_outside = np.where(nb_t < 0, True, outside_t[np.maximum(nb_t, 0)])
        on_contour = solid_t & across_outside
        starts.append(simplices_t3[on_contour, (k + 1) % 3])
        ends.append(simplices_t3[on_contour, (k + 2) % 3])
        owner.append(np.flatnonzero(on_contour))
    start_e2 = vertices_k2[np.concatenate(starts)]
    end_e2 = vertices_k2[np.concatenate(ends)]
    owner_e = np.concatenate(owner)
    length_e = np.linalg.norm(end_e2 - start_e2, axis=1)

    exterior_len_t = np.bincount(owner_e, weights=length_e, minlength=len(simplices_t3))
    on_main = _main_solid_components(neighbors_t3, solid_t, exterior_len_t)[owner_e]
    start_e2, end_e2, length_e = start_e2[on_main], end_e2[on_main], length_e[on_main]

    n_samples_e = np.ceil(length_e / step_m).astype(np.int64) + 1
    edge_of_sample = np.repeat(np.arange(len(length_e)), n_samples_e)
    first_sample_e = np.cumsum(n_samples_e) - n_samples_e
    t_s = (np.arange(len(edge_of_sample)) - first_sample_e[edge_of_sample]) / (n_samples_e[edge_of_sample] - 1)
    return start_e2[edge_of_sample] + t_s[:, None] * (end_e2 - start_e2)[edge_of_sample]


def alpha_cull(points_n2: np.ndarray, *, alpha_per_m: float = 0.5, d_cull_m: float = 0.5,
               voxel_m: float = 0.03, alpha_fine_per_m: float | None = None) -> CullResult:
    """Keep the points (XY, metres) within `d_cull_m` of the outer alpha-shape contour
    (see outer_alpha_contour for alpha_fine_per_m; None is the paper's single-scale shape).

    The distance is measured from each point's 2D voxel centroid (error <= voxel_m / sqrt(2)),
    which makes the stage independent of the raw point count.
    """
    if d_cull_m <= 0:
        raise ConfigError(f'd_cull must be positive, got {d_cull_m} m')
    centroids_k2, cell_of_point_n = voxel_downsample_2d(points_n2, voxel_m)
    spread_2 = np.linalg.svd(centroids_k2 - centroids_k2.mean(axis=0), compute_uv=False) if len(centroids_k2) > 2 \
        else np.zeros(2)
    if spread_2[-1] < 1e-6 * max(spread_2[0], 1e-9) or len(centroids_k2) < 3:
        raise InputError('the wall points are all on one line: a perimeter needs at least two non-parallel walls '
                         '(record more of the room)')
    contour_m2 = outer_alpha_contour(dilated_cell_centres(centroids_k2, voxel_m), alpha_per_m, step_m=voxel_m,
                                     alpha_fine_per_m=alpha_fine_per_m)
    dist_k, _ = cKDTree(contour_m2).query(centroids_k2, distance_upper_bound=d_cull_m)
    keep_cell_k = np.isfinite(dist_k)
    return CullResult(keep_mask_n=keep_cell_k[cell_of_point_n], contour_m2=contour_m2)


def subsample_exactly(indices_m: np.ndarray, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly `n_points` of `indices_m`: without replacement when there are enough, else all of
    them plus random repeats (fixed-size input for a learned clusterer)."""
    if len(indices_m) == 0:
        raise InputError('no wall point survived alpha culling (raise d_cull or lower alpha)')
    if n_points <= 0:
        raise ConfigError(f'the number of points to keep must be positive, got {n_points}')
    if len(indices_m) >= n_points:
        return np.sort(rng.choice(indices_m, size=n_points, replace=False))
    extra = rng.choice(indices_m, size=n_points - len(indices_m), replace=True)
    return np.sort(np.concatenate([indices_m, extra]))
